"""Test helper: true people -> Blobs through safetyd.camera.FisheyeCamera.

A person is an upright capsule (radius r, height h) at (x, y).  Each camera
reports the azimuth of the capsule's axis and the incidences of the head's
and feet's near edges (the feet clipped at the lens's field of view), with
Gaussian bearing noise and random misses.  Independent of safetyd.localisation:
it samples the capsule's surface and takes the extreme incidences, instead of
the closed-form sphere tangents the localiser uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safetyd.camera import FisheyeCamera
from safetyd.config import load_zones
from safetyd.types import Blob


@dataclass(frozen=True)
class Person:
    xy: tuple[float, float]
    height: float = 1.75
    radius: float = 0.22
    pid: int = 0


def cameras(zones: str = "zones/lab.yaml") -> list[FisheyeCamera]:
    return [FisheyeCamera.from_config(c) for c in load_zones(zones).cameras]


def _capsule_points(p: Person, n_ring: int = 72, n_z: int = 24) -> np.ndarray:
    """Surface samples (N, 3) of the person's capsule."""
    r, h = p.radius, p.height
    phi = np.linspace(-math.pi, math.pi, n_ring, endpoint=False)
    pts = []
    # end hemispheres (elevation samples) and the cylinder
    for el in np.linspace(0.0, math.pi / 2, n_z):
        ring = np.stack([np.cos(phi) * math.cos(el), np.sin(phi) * math.cos(el),
                         np.full_like(phi, math.sin(el))], axis=1) * r
        pts.append(ring + [p.xy[0], p.xy[1], h - r])
        pts.append(ring * [1, 1, -1] + [p.xy[0], p.xy[1], r])
    for z in np.linspace(r, h - r, n_z):
        pts.append(np.stack([p.xy[0] + r * np.cos(phi), p.xy[1] + r * np.sin(phi),
                             np.full_like(phi, z)], axis=1))
    return np.concatenate(pts)


def project(cam: FisheyeCamera, p: Person, stamp: float, width: bool = False) -> Blob | None:
    """Noise-free blob of one person in one camera, None if not in view.
    width: also the half azimuth span of the visible surface samples
    (``Blob.half_width``; NaN otherwise)."""
    pts = _capsule_points(p)
    theta, alpha = cam.bearing_base(pts)
    vis = alpha <= cam.max_incidence
    if not np.any(vis):
        return None
    axis_theta = float(cam.bearing_base(np.array([[p.xy[0], p.xy[1], p.height - p.radius]]))[0][0])
    a_top = float(np.min(alpha[vis]))
    # the blob reaches the image circle when any part of the body is beyond the view
    a_bot = float(cam.max_incidence) if not np.all(vis) else float(np.max(alpha))
    px = cam.bearing_to_pixel(theta[vis], alpha[vis])
    lo, hi = px.min(axis=0), px.max(axis=0)
    half_width = math.nan
    if width:
        rel = (theta[vis] - axis_theta + math.pi) % (2 * math.pi) - math.pi
        half_width = 0.5 * float(rel.max() - rel.min())
    return Blob(camera=cam.name, stamp=stamp, azimuth=axis_theta, incidence_top=a_top,
                incidence_bottom=a_bot, area_px=int(vis.sum()),
                bbox_px=(int(lo[0]), int(lo[1]), int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1),
                centroid_px=(float(px[:, 0].mean()), float(px[:, 1].mean())), pattern_id=p.pid,
                half_width=half_width)


def observe(cams: list[FisheyeCamera], people: list[Person], stamp: float,
            rng: np.random.Generator | None = None, sigma_deg: float = 0.7,
            miss_p: float = 0.0, hidden: set[int] = frozenset(), width: bool = False) -> list[Blob]:
    """Blobs of every visible person in every camera at one instant.

    rng None: no noise, no misses.  hidden: person ids no camera reports.
    width: the blobs carry their half width (noise-free).
    """
    out = []
    s = math.radians(sigma_deg)
    for cam in cams:
        for p in people:
            if p.pid in hidden:
                continue
            b = project(cam, p, stamp, width=width)
            if b is None:
                continue
            if rng is not None:
                if rng.random() < miss_p:
                    continue
                dt, da = rng.normal(0.0, s, 2)
                b = Blob(camera=b.camera, stamp=b.stamp, azimuth=b.azimuth + dt,
                         incidence_top=b.incidence_top + da,
                         incidence_bottom=min(b.incidence_bottom + rng.normal(0.0, s), cam.max_incidence),
                         area_px=b.area_px, bbox_px=b.bbox_px, centroid_px=b.centroid_px,
                         pattern_id=b.pattern_id, half_width=b.half_width)
            out.append(b)
    return out


def walk(path: list[tuple[float, float, float]], t: float) -> tuple[float, float]:
    """Piecewise-linear position on [(t, x, y), ...]; standing at the ends."""
    ts = [w[0] for w in path]
    if t <= ts[0]:
        return path[0][1], path[0][2]
    if t >= ts[-1]:
        return path[-1][1], path[-1][2]
    k = int(np.searchsorted(ts, t, side="right")) - 1
    (t0, x0, y0), (t1, x1, y1) = path[k], path[k + 1]
    f = (t - t0) / (t1 - t0)
    return x0 + f * (x1 - x0), y0 + f * (y1 - y0)
