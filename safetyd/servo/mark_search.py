"""The tool pose from the mark found anywhere in the frames, without the encoders.

The pose cross-check (``safetyd.pose_check``) looks for the mark near where
the encoder pose puts it, which is what keeps a person's clothing of a mark
colour from being taken for the mark; but an encoder error large enough to
move the mark's image out of that window gives no estimate at all.  This
search does not lean on the encoders:

1. **Candidates.** In every camera's lens circle, the five largest blobs of
   each of the mark's five colours (``MarkDetector.candidates``), no larger
   than a whole sphere at ``min_range_m`` from the camera.
2. **Hypotheses.** In each camera, the choices of at most one candidate per
   colour with at least ``min_points`` colours that could be one mark (every
   two blobs' radii within 2.5x and at most 10 radii apart: a backtracking
   walk, so clutter costs little), most colours and largest candidates first,
   at most ``max_hypotheses`` (30) of them: the tool pose that projects the
   mark's points onto them (PnP on the rays, ``cv2.SOLVEPNP_SQPNP``); the
   first within ``max_rms_px`` of reprojection error with the tool within the
   arm's reach is the camera's hypothesis, the best of all cameras the search's.
3. **Estimate.** In every camera, the candidate nearest each point's
   projection from the hypothesis (within 15 px) that shows 0.5-1.5 of a
   whole sphere's area (there is no arm occlusion model without trusted
   joint angles: mostly hidden spheres are left out); the pose check's
   estimator (``safetyd.servo.pose_estimate``: virtual visual servoing over
   all cameras, its own acceptance test) from there; once more with the
   candidates within 4 px of that estimate's projection.  It reports in how
   many cameras two or more points were found: the pose check takes a
   gross disagreement (a latched FAULT) only from two such views.

What can fool it is four or more blobs of four different mark colours that
a rigid mark could project onto within a pixel or two, in two cameras at
once: clothing does not line up like that by chance (a second copy of the
mark would).  ``tests/test_servo_mark_search.py`` measures it on rendered
frames: gross encoder errors found, people in every mark colour and in
confetti of them not taken for the mark, and the cost bounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from safetyd.servo.mark import MARK_SPHERE_RADIUS_M, MarkBlob, MarkDetector, expected_areas_px
from safetyd.servo.pose_estimate import default_points_tool, estimate_tool_pose
from safetyd.types import FloatArray


@dataclass(frozen=True)
class SearchSettings:
    per_colour: int = 5            # candidates per colour and camera
    min_points: int = 4            # colours a hypothesis needs in one camera
    max_radius_ratio: float = 2.5  # two blobs of one mark: radii within this factor
    max_spread: float = 10.0       # ... and at most this many (larger) radii apart
    max_hypotheses: int = 30       # PnP fits per camera at most (the cost's bound: ~0.15 ms each)
    min_area_ratio: float = 0.5    # a point of the estimate shows at least this much of a whole sphere
    max_rms_px: float = 2.5        # a hypothesis' reprojection error (its PnP)
    max_incidence_deg: float = 80.0    # rays beyond this leave PnP's plane (z -> 0)
    min_range_m: float = 0.15      # the nearest a mark sphere comes to a camera (bounds a candidate's area)
    reach_m: float = 1.6           # the tool's farthest distance from the base origin (PA10: ~1.3 m)


class MarkSearch:
    """``estimate(cameras, images)``: the tool pose (X_B_tool) or None."""

    def __init__(self, detector: MarkDetector | None = None, settings: SearchSettings = SearchSettings(),
                 points_tool: dict[str, FloatArray] | None = None):
        self.detector = detector or MarkDetector()
        self.settings = settings
        self.points_tool = default_points_tool() if points_tool is None else points_tool
        self._valid: dict[tuple, np.ndarray] = {}

    def _lens(self, cam, shape) -> np.ndarray | None:
        """The camera's lens circle, or None for a frame of another size than
        the camera's (searched whole: the mask would not fit it)."""
        key = (cam.name, cam.cx, cam.cy, cam.radius_px, cam.fov)
        if key not in self._valid:
            self._valid[key] = cam.circle_mask()
        mask = self._valid[key]
        return mask if mask.shape == tuple(shape[:2]) else None

    def candidates(self, cameras: Sequence, images: Sequence[np.ndarray]) -> list[dict[str, list[MarkBlob]]]:
        """Per camera, {point name: its colour's blobs, largest first}."""
        st = self.settings
        k_max = max(float(c.radius_px) for c in cameras) * 2.0 / math.pi
        beta = math.asin(min(1.0, MARK_SPHERE_RADIUS_M / st.min_range_m))
        # a whole sphere at min_range_m, stretched as at 90 deg incidence (pi/2): the largest a mark blob gets
        max_area = math.pi * (k_max * beta) ** 2 * (math.pi / 2) * 1.5
        return [{n: b for n, b in self.detector.candidates(img, self._lens(cam, img.shape), st.per_colour,
                                                             max_area).items() if n in self.points_tool}
                for cam, img in zip(cameras, images)]

    def _combinations(self, cands: dict[str, list[MarkBlob]]) -> list[tuple[tuple[str, int], ...]]:
        """Choices of at most one candidate per colour, at least ``min_points``
        colours, that could be one mark: every two blobs' radii within
        ``max_radius_ratio`` and their distance within ``max_spread`` radii
        (the spheres are 0.03 m, at most ~0.15 m apart and at about the same
        range: at most ~8 radii apart in the image).  Most colours first, then
        the candidates' ranks (largest first); at most ``max_hypotheses``."""
        st = self.settings
        names = list(cands)
        r = {n: [math.sqrt(b.area_px / math.pi) for b in cands[n]] for n in names}
        found: list[tuple[tuple[str, int], ...]] = []

        def fits(n, i, chosen):
            ri, pi = r[n][i], cands[n][i].px
            for m, j in chosen:
                rj = r[m][j]
                if max(ri, rj) > st.max_radius_ratio * min(ri, rj):
                    return False
                if math.hypot(*(pi - cands[m][j].px)) > st.max_spread * max(ri, rj):
                    return False
            return True

        def walk(k, chosen, skipped):
            if len(found) >= 50 * st.max_hypotheses:
                return
            if k == len(names):
                if len(chosen) >= st.min_points:
                    found.append(tuple(chosen))
                return
            n = names[k]
            for i in range(len(cands[n])):
                if fits(n, i, chosen):
                    walk(k + 1, chosen + [(n, i)], skipped)
            if len(names) - skipped - 1 >= st.min_points:
                walk(k + 1, chosen, skipped + 1)

        walk(0, [], 0)
        found.sort(key=lambda c: (-len(c), sum(i for _, i in c)))         # stable
        return found[:st.max_hypotheses]

    def hypothesis(self, cameras: Sequence, images: Sequence[np.ndarray],
                   candidates: list[dict[str, list[MarkBlob]]] | None = None) -> tuple[FloatArray, float] | None:
        """(X_B_tool, rms px) of the best single-camera hypothesis, or None.

        In each camera the choices that could be one mark (``_combinations``)
        are tried in their order, and the first whose PnP fits within
        ``max_rms_px`` with the tool within reach is that camera's hypothesis."""
        st = self.settings
        cands_all = self.candidates(cameras, images) if candidates is None else candidates
        a_max = math.cos(math.radians(st.max_incidence_deg))
        best: tuple[FloatArray, float] | None = None
        for cam, cands in zip(cameras, cands_all):
            if len(cands) < st.min_points:
                continue
            rays = {n: cam.unproject(np.array([b.px for b in cands[n]])) for n in cands}
            for combo in self._combinations(cands):
                R_ = np.array([rays[n][i] for n, i in combo])
                if (R_[:, 2] < a_max).any():
                    continue
                got = self._pnp(cam, np.array([self.points_tool[n] for n, _ in combo]), R_)
                if got is not None and got[1] <= st.max_rms_px and float(np.linalg.norm(got[0][:3, 3])) <= st.reach_m:
                    if best is None or got[1] < best[1]:
                        best = got
                    break
        return best

    @staticmethod
    def _pnp(cam, P_T: FloatArray, rays_C: FloatArray) -> tuple[FloatArray, float] | None:
        """X_B_tool from tool-frame points and their unit rays in the camera
        frame, and the RMS reprojection error in fisheye pixels."""
        img = (rays_C[:, :2] / rays_C[:, 2:3]).astype(np.float64)
        try:
            ok, rvec, tvec = cv2.solvePnP(P_T.astype(np.float64), img, np.eye(3), None, flags=cv2.SOLVEPNP_SQPNP)
        except cv2.error:
            return None
        if not ok:
            return None
        R, _ = cv2.Rodrigues(rvec)
        X_CT = np.eye(4)
        X_CT[:3, :3], X_CT[:3, 3] = R, tvec.ravel()
        p_C = P_T @ R.T + tvec.ravel()
        if (p_C[:, 2] <= 0).any():
            return None
        px, _ = cam.project_camera(p_C)
        obs = cam.bearing_to_pixel(*cam.ray_to_bearing(rays_C))
        rms = float(np.sqrt(np.mean(np.sum((px - obs) ** 2, axis=1))))
        return cam.X_BC @ X_CT, rms

    def _associate(self, cameras, cands_all, X_BT, tol_px) -> list[dict[str, FloatArray]]:
        """Per camera, {name: px} of the candidate nearest each mark point's
        projection from X_BT, within tol_px and showing 0.5-1.5 of a whole
        sphere's area there (no arm occlusion model: partly hidden spheres out)."""
        names = list(self.points_tool)
        P_B = np.stack([X_BT[:3, :3] @ self.points_tool[n] + X_BT[:3, 3] for n in names])
        out = []
        for cam, cands in zip(cameras, cands_all):
            px, inside = cam.project_base(P_B)
            areas = expected_areas_px(cam, P_B)
            ob = {}
            for i, n in enumerate(names):
                if not inside[i] or n not in cands:
                    continue
                d = [float(np.hypot(*(b.px - px[i]))) for b in cands[n]]
                j = int(np.argmin(d))
                if d[j] <= tol_px and self.settings.min_area_ratio <= cands[n][j].area_px / areas[i] <= 1.5:
                    ob[n] = cands[n][j].px
            out.append(ob)
        return out

    def estimate(self, cameras: Sequence, images: Sequence[np.ndarray]) -> tuple[FloatArray, float, int] | None:
        """(X_B_tool, rms px, views) refined over every camera, or None when no
        hypothesis or the estimator does not accept the refinement.  The
        candidates nearest the hypothesis' projection (within 15 px) give a
        first estimate, those nearest that estimate's (within 4 px) the final
        one; views: the cameras in which at least two points of it were found
        (two views of one rigid mark: what clothing does not fake)."""
        cands = self.candidates(cameras, images)
        h = self.hypothesis(cameras, images, cands)
        if h is None:
            return None
        X, rms, ok = h[0], h[1], False
        for tol in (15.0, 4.0):
            obs = self._associate(cameras, cands, X, tol)
            X, rms, ok = estimate_tool_pose(list(cameras), obs, X, points_tool=self.points_tool)
            if not ok:
                return None
        return X, rms, sum(len(o) >= 2 for o in obs)
