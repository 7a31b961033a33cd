"""Which part of each of the mark's spheres a camera sees, from the arm model.

The mark's spheres touch the last link (each one sinks ~5 mm into the w2
capsule, ``mark0`` half of its radius) and hide each other from some views.
A partly hidden sphere's blob centroid is the centroid of its *visible*
part, 0.5-2 px from the projection of its centre, which is what the pose
estimator fits: on random poses that bias, not pixel noise, was the largest
error of the visual pose (docs/servoing.md §4).

The arm's visual geometry (the URDF's visual capsules and spheres, posed
at the encoder joint positions) predicts it: the sphere's image (radius
k beta radially, k beta alpha/sin(alpha) tangentially) is sampled on 3 rings
x 12 azimuths, each sample cast as a ray; it belongs to the sphere's image
if the ray hits the sphere, and is visible if no other shape whose bounding
cone overlaps the sphere's is hit nearer.  With area weights per sample:

    offset_px = centroid(visible samples) - centroid(all samples)      (2,)
    visible   = |visible samples| / |all samples|                      in [0, 1]

``safetyd.servo.mark.observe_weighted`` uses the offset's *direction* only
(its size comes from the blob's own area: the rendered shapes hide less than
these), see docs/servoing.md section 4.  Spheres whose bounding cone
overlaps no other shape's get (0, 0) and 1 without casting.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from safetyd import geometry
from safetyd.arm_model import MARK_LINKS
from safetyd.servo import interaction
from safetyd.types import FloatArray


@dataclass(frozen=True)
class _Shape:
    link: str
    a: FloatArray            # (3,) segment end in the link frame (a == b: a sphere)
    b: FloatArray
    radius: float


def _visual_shapes(urdf_path: str) -> list[_Shape]:
    root = ET.parse(urdf_path).getroot()
    out = []
    for link in root.findall("link"):
        for v in link.findall("visual"):
            g = v.find("geometry")
            o = v.find("origin")
            xyz = np.array([float(x) for x in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
            rpy = [float(x) for x in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
            ax = geometry.rot_rpy(*rpy)[:, 2]
            cap = g.find("capsule") if g.find("capsule") is not None else g.find("cylinder")
            if cap is not None:
                half = 0.5 * float(cap.get("length"))
                out.append(_Shape(link.get("name"), xyz - half * ax, xyz + half * ax, float(cap.get("radius"))))
            elif g.find("sphere") is not None:
                out.append(_Shape(link.get("name"), xyz, xyz.copy(), float(g.find("sphere").get("radius"))))
    return out


def _capsule_entry(o: FloatArray, d: FloatArray, pa: FloatArray, pb: FloatArray, r: FloatArray) -> FloatArray:
    """(N, S) distance along unit rays o + t d (d (N, 3), o (3,)) to their first
    hit of each capsule pa[s]-pb[s] of radius r[s] ((S, 3), (S, 3), (S,));
    inf where the ray misses.  A sphere is pa == pb.  (Cylinder body: the
    quadratic in t of the distance to the axis, kept where the foot lies
    between the ends; else the nearer of the two end spheres.)"""
    ba = pb - pa
    oa = o - pa
    ob = o - pb
    baba = np.einsum("ij,ij->i", ba, ba)
    baoa = np.einsum("ij,ij->i", ba, oa)
    bard = d @ ba.T
    rdoa = d @ oa.T
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * np.einsum("ij,ij->i", oa, oa) - baoa * baoa - r * r * baba
    h = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        tc = (-b - np.sqrt(h)) / a
        y = baoa + tc * bard
        body = (h >= 0) & (a > 1e-12) & (y > 0) & (y < baba) & (tc > 0)
        t = np.where(body, tc, np.inf)
        for oc in (oa, ob):
            bb = d @ oc.T
            hh = bb * bb - (np.einsum("ij,ij->i", oc, oc) - r * r)
            tt = -bb - np.sqrt(hh)
            t = np.where(~body & (hh >= 0) & (tt > 0), np.minimum(t, tt), t)
    return t


class MarkOcclusion:
    """Predicted visible part of each mark sphere, per camera, from the
    arm's visual geometry at joint positions q."""

    def __init__(self, arm):
        self.arm = arm
        self.shapes = _visual_shapes(arm.path)
        self.marks = {s.link: s for s in self.shapes if s.link in MARK_LINKS}
        self._a = np.array([s.a for s in self.shapes], dtype=float).reshape(-1, 3)
        self._b = np.array([s.b for s in self.shapes], dtype=float).reshape(-1, 3)
        self._r = np.array([s.radius for s in self.shapes], dtype=float)

    def posed_shapes(self, q, poses=None) -> tuple[list[str], FloatArray, FloatArray, FloatArray]:
        """(link names, pa (S, 3), pb (S, 3), radii (S,)): the visual shapes in the base frame."""
        poses = self.arm.link_poses(q) if poses is None else poses
        keep = [i for i, s in enumerate(self.shapes) if s.link in poses]
        X = np.stack([poses[self.shapes[i].link] for i in keep])             # (S, 4, 4)
        R, t = X[:, :3, :3], X[:, :3, 3]
        pa = np.einsum("sij,sj->si", R, self._a[keep]) + t
        pb = np.einsum("sij,sj->si", R, self._b[keep]) + t
        return [self.shapes[i].link for i in keep], pa, pb, self._r[keep]

    def predict(self, camera, q, poses=None, only=None) -> dict[str, tuple[FloatArray, float]]:
        """{mark name: (offset_px (2,), visible fraction)} for the marks in
        camera's field of view (see the module docstring); only: optional
        collection of the mark names wanted."""
        return self.predict_posed(camera, self.posed_shapes(q, poses), only)

    def predict_posed(self, camera, shapes, only=None) -> dict[str, tuple[FloatArray, float]]:
        """``predict`` from ``posed_shapes(q)`` (to pose them once for every camera)."""
        names, pa, pb, rad = shapes
        marks = np.array([i for i, n in enumerate(names) if n in self.marks and (only is None or n in only)],
                         dtype=int)
        if len(marks) == 0:
            return {}
        o = camera.position_B
        k = interaction.pixel_scale(camera.radius_px)
        # bounding cone of every shape seen from the camera: unit direction u, half-angle
        c = 0.5 * (pa + pb) - o
        R = 0.5 * np.linalg.norm(pb - pa, axis=1) + rad
        dist = np.linalg.norm(c, axis=1)
        u = c / np.maximum(dist, 1e-12)[:, None]
        half = np.where(dist > R, np.arcsin(np.minimum(1.0, R / np.maximum(dist, 1e-12))), math.pi)
        # overlap[m, s]: the cone of mark m (row) and of shape s intersect (not itself)
        overlap_m = np.arccos(np.clip(u[marks] @ u.T, -1.0, 1.0)) < half[marks, None] + half[None, :]
        overlap_m[np.arange(len(marks)), marks] = False
        theta, alpha = camera.ray_to_bearing(geometry.transform_points(camera.X_CB, pa[marks]))
        px, inside = camera.bearing_to_pixel(theta, alpha), alpha <= camera.max_incidence
        hid = overlap_m.any(axis=1)
        out: dict[str, tuple[FloatArray, float]] = {names[i]: (np.zeros(2), 1.0) for i in marks[inside & ~hid]}
        sel = inside & hid
        if not sel.any():
            return out
        cast = marks[sel]
        # polar samples over each sphere's image: radius k beta radially, stretched by
        # alpha / sin(alpha) tangentially (beta = the sphere's angular radius)
        a = alpha[sel]
        rr = k * half[cast]
        rt = rr * np.where(a > 1e-6, a / np.sin(np.maximum(a, 1e-6)), 1.0)
        er = np.stack([np.cos(theta[sel]), np.sin(theta[sel])], axis=1)          # (C, 2) radial
        et = np.stack([-er[:, 1], er[:, 0]], axis=1)                             # tangential
        P = (px[sel][:, None, :] + (_RING_X[None, :] * rr[:, None])[:, :, None] * er[:, None, :]
             + (_RING_Y[None, :] * rt[:, None])[:, :, None] * et[:, None, :])   # (C, n_s, 2)
        n_s = len(_RING_W)
        d = camera.rays_base(P.reshape(-1, 2))
        own = np.repeat(cast, n_s)                                 # (N,) the shape each ray samples
        ov = overlap_m[sel]                                        # (C, S) rows of the cast marks
        need = ov.any(axis=0)
        need[cast] = True
        cols = np.nonzero(need)[0]
        t_all = _capsule_entry(o, d, pa[cols], pb[cols], rad[cols])   # (N, S') the shapes that matter
        t = np.full((len(own), len(names)), np.inf)
        t[:, cols] = t_all
        t_own = t[np.arange(len(own)), own]
        # a sample is hidden by a shape whose cone overlaps its sphere's and that it meets first
        hidden = (np.repeat(ov, n_s, axis=0) & (t < t_own[:, None])).any(axis=1)
        on = np.isfinite(t_own).reshape(len(cast), n_s)
        vis = (on & ~hidden.reshape(len(cast), n_s))
        w_on = on * _RING_W
        w_vis = vis * _RING_W
        s_on, s_vis = w_on.sum(axis=1), w_vis.sum(axis=1)
        for c_, i in enumerate(cast):
            if s_on[c_] <= 0:
                continue
            if s_vis[c_] <= 0:
                out[names[i]] = (np.zeros(2), 0.0)
                continue
            offset = (w_vis[c_] @ P[c_]) / s_vis[c_] - (w_on[c_] @ P[c_]) / s_on[c_]
            out[names[i]] = (offset, float(s_vis[c_] / s_on[c_]))
        return out


def _rings(n_r: int = 3, n_a: int = 12):
    """Polar sample pattern over the unit disc: x, y and area weights (sum 1)."""
    r = (np.arange(n_r) + 0.5) / n_r
    a = 2 * np.pi * (np.arange(n_a) + 0.5) / n_a
    R, A = np.meshgrid(r, a, indexing="ij")
    return (R * np.cos(A)).ravel(), (R * np.sin(A)).ravel(), R.ravel() / R.sum()


_RING_X, _RING_Y, _RING_W = _rings()
