"""Pose cross-check: the end-effector seen by the cameras against the encoders.

Each check takes the newest frame of every camera, looks for the colour
mark near where the encoder pose says it should be (safetyd.servo.mark),
estimates the tool pose from the pixels found (safetyd.servo.pose_estimate:
virtual visual servoing on the fisheye model), and returns the distance
between that position and the encoder's, both at the frame's capture time.
A biased or slipped encoder shows as a distance above
``health.max_pose_error_m``, which the supervisor turns into a latched FAULT.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from safetyd.arm_model import MARK_LINKS, ArmModel
from safetyd.camera import FisheyeCamera
from safetyd.types import Frame


class JointHistory:
    """The last ``horizon_s`` of encoder readings, to look up the joint
    positions at a frame's capture stamp (linear interpolation)."""

    def __init__(self, horizon_s: float = 1.0):
        self.horizon_s = horizon_s
        self._h: deque[tuple[float, np.ndarray]] = deque()

    def add(self, stamp: float, q: np.ndarray) -> None:
        if self._h and stamp <= self._h[-1][0]:
            return
        self._h.append((stamp, np.asarray(q, float)))
        while self._h and self._h[0][0] < stamp - self.horizon_s:
            self._h.popleft()

    def at(self, stamp: float) -> np.ndarray | None:
        if not self._h:
            return None
        if stamp <= self._h[0][0]:
            return self._h[0][1] if self._h[0][0] - stamp < 0.05 else None
        for (t0, q0), (t1, q1) in zip(self._h, list(self._h)[1:]):
            if t0 <= stamp <= t1:
                w = (stamp - t0) / (t1 - t0) if t1 > t0 else 0.0
                return (1 - w) * q0 + w * q1
        last_t, last_q = self._h[-1]
        return last_q if stamp - last_t < 0.05 else None


def one_joint_miss_m(arm: ArmModel, q: np.ndarray, p_B: np.ndarray) -> float:
    """Distance (m) from p_B to the nearest tool position that the encoder
    reading q with one joint angle changed (any amount) would give: turning
    joint j alone moves the tool on a circle about j's axis, so the distance
    is to the nearest of those circles (closed form; joint limits ignored)."""
    p = arm.tool_pose(q)[:3, 3]
    p_B = np.asarray(p_B, float)
    best = float(np.linalg.norm(p_B - p))
    for o, axis in arm.joint_frames(q):
        rel = p - o
        c = o + axis * float(rel @ axis)
        rho = float(np.linalg.norm(rel - axis * float(rel @ axis)))
        x = p_B - c
        h = float(x @ axis)
        best = min(best, math.hypot(h, float(np.linalg.norm(x - axis * h)) - rho))
    return best


class PoseCheck:
    """Reports the *smallest* disagreement of the last ``confirm`` estimates:
    a biased encoder disagrees in every check and still shows (after
    ``confirm`` checks: the daemon checks every third frame set, so about
    0.6 s at 15 fps), while one frame's outlier (a mark point half hidden by
    a hand) cannot latch a FAULT on its own.

    The mark is looked for near where the encoder pose puts it (the window
    keeps clothing of a mark colour from being taken for it).  An encoder
    error large enough to move the mark's image out of that window (joint 1
    off by about 40 degrees or more in the lab) leaves that search empty;
    then the mark is searched for anywhere in the frames without the
    encoders (``safetyd.servo.mark_search``).  That estimate counts only
    when it agrees with the encoders (within half of ``agree_m``, seen in
    two cameras; it then refreshes the newest estimate's age but never
    lowers what the window's checks reported) or disagrees
    grossly (by ``gross_m`` or more, and seen in two cameras at least, or
    where one wrong joint angle would have put the tool, ``one_joint_miss_m``:
    a latched FAULT is not made of one camera's blobs, which clothing of the
    mark's colours can line up): in between, a partly hidden sphere
    (no arm occlusion model without trusted joint angles) could bias it by
    a few centimetres, and the window search is the judge there.  With no
    estimate at all, health stops the arm once the newest estimate is
    ``health.max_pose_check_age_s`` old (reason ``pose_unverified``;
    docs/supervisor.md "Encoder and vision")."""

    def __init__(self, cameras: list[FisheyeCamera], arm: ArmModel, confirm: int = 3,
                 agree_m: float = 0.05, gross_m: float = 0.15, search_anywhere: bool = True):
        from safetyd.servo.mark import MarkDetector
        from safetyd.servo.mark_search import MarkSearch
        from safetyd.servo.occlusion import MarkOcclusion
        self.cameras = cameras
        self.arm = arm
        self.detector = MarkDetector()
        self.occlusion = MarkOcclusion(arm)
        self.search = MarkSearch(self.detector, points_tool=arm.mark_points_tool()) if search_anywhere else None
        self.agree_m = agree_m
        self.gross_m = gross_m
        self.last_rms_px: float | None = None
        self.last_searched = False          # the last estimate came from the search anywhere
        self._recent: deque[float] = deque(maxlen=confirm)

    def error_m(self, frames: list[Frame], history: JointHistory) -> float | None:
        """Tool position disagreement (m), or None when there is no estimate
        (no frames this cycle, mark hidden, estimator not converged)."""
        from safetyd.servo.mark import observe_weighted
        from safetyd.servo.pose_estimate import estimate_tool_pose, pose_disagreement

        newest: dict[str, Frame] = {}
        for f in frames:
            if f.camera not in newest or f.stamp > newest[f.camera].stamp:
                newest[f.camera] = f
        if not newest:
            return None
        stamp = max(f.stamp for f in newest.values())
        q = history.at(stamp)
        if q is None:
            return None
        poses = self.arm.link_poses(q)
        mark_B = {n: poses[n][:3, 3].copy() for n in MARK_LINKS if n in poses}
        shapes = self.occlusion.posed_shapes(q, poses)
        cams, obs, weights, images = [], [], [], []
        for cam in self.cameras:
            f = newest.get(cam.name)
            if f is None or abs(f.stamp - stamp) > 1e-3:
                continue
            images.append(f.image)
            # the occlusion prediction only for the blobs that show part of a sphere
            o, w = observe_weighted(cam, f.image, mark_B, self.detector,
                                    occlusion=lambda names, cam=cam: self.occlusion.predict_posed(cam, shapes, names))
            cams.append(cam)
            obs.append(o)
            weights.append(w)
        X_enc = poses["tool"]
        X, rms, ok = estimate_tool_pose(cams, obs, X_enc, weights=weights)
        self.last_rms_px = rms
        self.last_searched = False
        if ok:
            dp, _ = pose_disagreement(X, X_enc)
        else:
            found = self.search.estimate(cams, images) if self.search is not None and cams else None
            if found is None:
                return None
            dp, _ = pose_disagreement(found[0], X_enc)
            if dp <= self.agree_m:
                # the search is good to 2-3 cm, and the smallest of the last checks is reported: an agreement of
                # its own must not hide a real error just above the limit (a review found 6.5 cm reported as
                # 4.5 cm for ever).  It counts only from two views and well inside the limit, it does not enter
                # the window's record, and it reports no less than that record: it refreshes, never lowers
                if dp > 0.5 * self.agree_m or found[2] < 2:
                    return None
                self.last_rms_px = found[1]
                self.last_searched = True
                full = len(self._recent) == self._recent.maxlen
                return max(dp, min(self._recent)) if full else dp
            if dp < self.gross_m:               # in between: a partly hidden sphere could have pulled it
                return None
            if found[2] < 2 and one_joint_miss_m(self.arm, q, found[0][:3, 3]) > 0.03:
                # one camera's blobs can line up like a mark (clothing in its colours): a gross error, a latched
                # FAULT, needs two views, or a tool where one wrong joint angle would have put it
                return None
            self.last_rms_px = found[1]
            self.last_searched = True
        self._recent.append(dp)
        if len(self._recent) < self._recent.maxlen:
            return None
        return min(self._recent)
