"""CPU fisheye rendering: perspective cube faces, then one remap.

For each camera the lens's rays (from ``safetyd.camera.FisheyeCamera``, the
equidistant model the daemon uses) are assigned to the cube face whose
forward axis they are closest to.  Each face is rendered by pybullet's
TinyRenderer with an off-centre frustum that covers only the part of the face
the lens sees (for a 185 degree lens: the whole up face and the upper ~54 % of
the four side faces), all faces are stacked into one atlas, and one
``cv2.remap`` with a precomputed map turns the atlas into the 640x480
equidistant image.  Pixels outside the lens circle are black.

Face geometry: a face has forward f, right r and up u (unit, camera frame C).
A ray d in C lands on the face's image plane at tangent coordinates

    s = (d . r) / (d . f),   t = (d . u) / (d . f)

and in a face image of ``face_px`` pixels per 2 units of tangent, covering
[s0, s1] x [t0, t1], at column ``(s - s0) / (s1 - s0) * W`` and row
``(t1 - t) / (t1 - t0) * H - 1`` (TinyRenderer samples pixel i at i, not at
i + 0.5, and flips rows; measured, see tests/test_sim_render.py).

Only the arm and the people are rasterised per frame: the static room is
rendered once per camera (``capture_background``) with its depth, and each
frame's bodies are composited over it where they are nearer.

Antialiasing (``supersample`` = k > 1): the faces are rasterised, and
composited, at k x their size (the same frustum, k x k samples per face
pixel), and each block of k x k samples is averaged (``cv2.INTER_AREA``) into
one face pixel before the remap: a real sensor integrates the light over each
pixel's area, the TinyRenderer samples one point per pixel, and the colour
mark's sphere centroids inherit that aliasing (docs/servoing.md section 4).
The averaged pixel I sits at the mean of its samples' positions, k I +
(k - 1)/2 in sample units, so the remap's coordinates shift by -(k - 1)/(2k)
in columns and, rows being flipped, by +(k - 1)/(2k) in rows.  The body ids
come from the nearest sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as p

from safetyd.camera.fisheye import FisheyeCamera

NEAR_M = 0.02
FAR_M = 40.0
PAD_PX = 2            # extra face pixels around the used area, for bilinear taps

# (forward, up) of the six cube faces in the camera frame C; right = u x (-f)
_FACES = {
    "up": ((0, 0, 1), (0, -1, 0)),
    "px": ((1, 0, 0), (0, 0, 1)),
    "nx": ((-1, 0, 0), (0, 0, 1)),
    "py": ((0, 1, 0), (0, 0, 1)),
    "ny": ((0, -1, 0), (0, 0, 1)),
    "down": ((0, 0, -1), (0, 1, 0)),
}

# scene lighting of the TinyRenderer (position of the light; ambient/diffuse share)
LIGHT_DIRECTION = (0.6, 0.4, -1.0)
LIGHT_AMBIENT = 0.55
LIGHT_DIFFUSE = 0.55
LIGHT_SPECULAR = 0.05


@dataclass(frozen=True)
class _Face:
    name: str
    f: np.ndarray          # (3,) camera frame
    u: np.ndarray
    r: np.ndarray
    width: int
    height: int
    row0: int              # first row of this face in the atlas
    projection: tuple      # pybullet projection matrix (16,)


class FisheyeRenderer:
    """Renders one fisheye camera of a pybullet world.

    render(client) -> (bgr (H, W, 3) uint8, body (H, W) int32): the colour
    image (before lighting and sensor effects) and, per pixel, the pybullet
    body unique id seen there (-1 for none / outside the circle).
    """

    def __init__(self, camera: FisheyeCamera, face_px: int = 192, supersample: int = 1):
        self.camera = camera
        self.face_px = int(face_px)
        self.supersample = int(supersample)
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        H, W = camera.height, camera.width
        cols, rows = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        px = np.stack([cols.ravel(), rows.ravel()], axis=1)
        d = camera.unproject(px)                                   # (H*W, 3) in C
        theta, alpha = camera.pixel_to_bearing(px)
        inside = alpha <= camera.max_incidence
        self.circle = inside.reshape(H, W)

        fwd = np.array([v[0] for v in _FACES.values()], dtype=float)
        which = np.argmax(d @ fwd.T, axis=1)
        names = list(_FACES)
        faces: list[_Face] = []
        map_x = np.full(H * W, -10.0, dtype=np.float32)
        map_y = np.full(H * W, -10.0, dtype=np.float32)
        half = self.face_px / 2.0                                   # pixels per unit tangent
        row0 = 0
        for k, name in enumerate(names):
            sel = inside & (which == k)
            if not np.any(sel):
                continue
            f = np.array(_FACES[name][0], dtype=float)
            u = np.array(_FACES[name][1], dtype=float)
            r = np.cross(u, -f)
            dk = d[sel]
            depth = dk @ f
            s = (dk @ r) / depth
            t = (dk @ u) / depth
            pad = (PAD_PX + 1) / half
            s0, s1 = max(s.min() - pad, -1.0 - pad), min(s.max() + pad, 1.0 + pad)
            t0, t1 = max(t.min() - pad, -1.0 - pad), min(t.max() + pad, 1.0 + pad)
            w = int(math.ceil((s1 - s0) * half))
            h = int(math.ceil((t1 - t0) * half))
            s1 = s0 + w / half                                      # exact pixel pitch
            t0 = t1 - h / half
            proj = p.computeProjectionMatrix(s0 * NEAR_M, s1 * NEAR_M, t0 * NEAR_M, t1 * NEAR_M, NEAR_M, FAR_M)
            # TinyRenderer samples pixel (i, j) at i, j (no half-pixel offset) and flips the rows
            map_x[sel] = (s - s0) * half
            map_y[sel] = (t1 - t) * half - 1.0 + row0
            faces.append(_Face(name, f, u, r, w, h, row0, tuple(proj)))
            row0 += h
        self.faces = faces
        # one extra row at the bottom: a black / no-body sentinel for pixels outside the circle
        self.atlas_shape = (row0 + 1, max(fc.width for fc in faces))
        self.map_x = map_x.reshape(H, W)
        self.map_y = map_y.reshape(H, W)
        k = self.supersample
        # k x k samples averaged into one face pixel: it sits at their mean (see the module's doc)
        shift = np.float32((k - 1) / (2 * k))
        mx = np.where(inside, map_x - shift, map_x).reshape(H, W)
        my = np.where(inside, map_y + shift, map_y).reshape(H, W)
        self._m1, self._m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
        # the sampled (k x) atlas: rasterised, composited, then averaged down to atlas_shape
        self.sample_shape = (self.atlas_shape[0] * k, self.atlas_shape[1] * k)
        # nearest sample for the segmentation (flat index, the sentinel row outside);
        # sample coordinates: (k map_x, k map_y + k - 1)
        ix = np.clip(np.rint(k * map_x), 0, self.sample_shape[1] - 1).astype(np.int64)
        iy = np.clip(np.rint(k * map_y + (k - 1)), 0, self.sample_shape[0] - 1).astype(np.int64)
        sentinel = (self.sample_shape[0] - 1) * self.sample_shape[1]
        self._nearest = np.where(inside, iy * self.sample_shape[1] + ix, sentinel).reshape(H, W)
        self._samples_rgb = np.zeros(self.sample_shape + (3,), dtype=np.uint8)
        # the atlas the remap reads (the samples themselves when k = 1)
        self._atlas_rgb = self._samples_rgb if k == 1 else np.zeros(self.atlas_shape + (3,), dtype=np.uint8)
        self._atlas_seg = np.full(self.sample_shape, -1, dtype=np.int32)
        self._bg_rgb = np.zeros(self.sample_shape + (3,), dtype=np.uint8)
        self._bg_depth = np.ones(self.sample_shape, dtype=np.float32)

    # ------------------------------------------------------------------
    def view_matrices(self) -> list[tuple]:
        """pybullet view matrices (column-major (16,)) of the faces."""
        X_BC = self.camera.X_BC
        R, e = X_BC[:3, :3], X_BC[:3, 3]
        out = []
        for fc in self.faces:
            r, u, b = R @ fc.r, R @ fc.u, -(R @ fc.f)
            V = np.eye(4)
            V[0, :3], V[1, :3], V[2, :3] = r, u, b
            V[:3, 3] = -V[:3, :3] @ e
            out.append(tuple(V.T.ravel()))
        return out

    def _render_faces(self, client: int, with_segmentation: bool):
        """Yield (face, rgba (h, w, 4), depth (h, w), seg (h, w) | None), with
        (h, w) the face's size times ``supersample``."""
        flags = 0 if with_segmentation else p.ER_NO_SEGMENTATION_MASK
        k = self.supersample
        for fc, V in zip(self.faces, self.view_matrices()):
            w, h = fc.width * k, fc.height * k
            res = p.getCameraImage(w, h, V, fc.projection,
                                   lightDirection=LIGHT_DIRECTION, shadow=0,
                                   lightAmbientCoeff=LIGHT_AMBIENT, lightDiffuseCoeff=LIGHT_DIFFUSE,
                                   lightSpecularCoeff=LIGHT_SPECULAR,
                                   renderer=p.ER_TINY_RENDERER, flags=flags, physicsClientId=client)
            rgba = np.asarray(res[2], dtype=np.uint8).reshape(h, w, 4)
            depth = np.asarray(res[3], dtype=np.float32).reshape(h, w)
            seg = np.asarray(res[4], dtype=np.int32).reshape(h, w) if with_segmentation else None
            yield fc, rgba, depth, seg

    def capture_background(self, client: int) -> None:
        """Render the static scene (everything now in ``client``) once; later
        ``render`` calls draw only what is in the client then, over it."""
        k = self.supersample
        bg = np.zeros(self.sample_shape + (3,), dtype=np.uint8)
        bg_depth = np.ones(self.sample_shape, dtype=np.float32)
        for fc, rgba, depth, _ in self._render_faces(client, False):
            bg[k * fc.row0:k * (fc.row0 + fc.height), :k * fc.width] = rgba[:, :, 2::-1]
            bg_depth[k * fc.row0:k * (fc.row0 + fc.height), :k * fc.width] = depth
        self._bg_rgb = bg
        self._bg_depth = bg_depth

    def render(self, client: int, with_segmentation: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Render the bodies now in ``client`` over the captured background.

        Returns the BGR image (H, W, 3) uint8 and, when asked, the body unique
        id per pixel (H, W) int32 (-1: background or outside the circle)."""
        k = self.supersample
        atlas = self._samples_rgb
        seg_atlas = self._atlas_seg
        np.copyto(atlas, self._bg_rgb)
        seg_atlas.fill(-1)
        for fc, rgba, depth, seg in self._render_faces(client, True):
            rows = slice(k * fc.row0, k * (fc.row0 + fc.height))
            cols = slice(0, k * fc.width)
            # a dynamic body wins where it was drawn and is nearer than the static scene
            fg = (seg >= 0) & (depth < self._bg_depth[rows, cols])
            np.copyto(atlas[rows, cols], rgba[:, :, 2::-1], where=fg[:, :, None])
            # pybullet packs (link + 1) << 24 into the id of a link's pixels: keep the body id
            np.copyto(seg_atlas[rows, cols], seg & 0xFFFFFF, where=fg)
        if k > 1:                       # each k x k block of samples -> one face pixel
            atlas = cv2.resize(atlas, (self.atlas_shape[1], self.atlas_shape[0]), dst=self._atlas_rgb,
                               interpolation=cv2.INTER_AREA)
        # outside the circle the maps point off the atlas: border value 0
        img = cv2.remap(atlas, self._m1, self._m2, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
        if not with_segmentation:
            return img, None
        body = seg_atlas.ravel()[self._nearest]
        return img, body
