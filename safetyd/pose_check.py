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


class PoseCheck:
    """Reports the *smallest* disagreement of the last ``confirm`` estimates:
    a biased encoder disagrees in every check and still shows (after
    ``confirm`` checks: the daemon checks every third frame set, so about
    0.6 s at 15 fps), while one frame's outlier (a mark point half hidden by
    a hand) cannot latch a FAULT on its own.

    Known limit: the mark is looked for near where the encoder pose puts it,
    so an encoder error large enough to move the mark's image out of that
    window (joint 1 off by about 40 degrees or more in the lab) gives no
    estimate at all, never a mismatch; health then stops the arm once the
    newest estimate is ``health.max_pose_check_age_s`` old (reason
    ``pose_unverified``; docs/supervisor.md "Encoder and vision")."""

    def __init__(self, cameras: list[FisheyeCamera], arm: ArmModel, confirm: int = 3):
        from safetyd.servo.mark import MarkDetector
        from safetyd.servo.occlusion import MarkOcclusion
        self.cameras = cameras
        self.arm = arm
        self.detector = MarkDetector()
        self.occlusion = MarkOcclusion(arm)
        self.last_rms_px: float | None = None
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
        cams, obs, weights = [], [], []
        for cam in self.cameras:
            f = newest.get(cam.name)
            if f is None or abs(f.stamp - stamp) > 1e-3:
                continue
            # the occlusion prediction only for the blobs that show part of a sphere
            o, w = observe_weighted(cam, f.image, mark_B, self.detector,
                                    occlusion=lambda names, cam=cam: self.occlusion.predict_posed(cam, shapes, names))
            cams.append(cam)
            obs.append(o)
            weights.append(w)
        X_enc = poses["tool"]
        X, rms, ok = estimate_tool_pose(cams, obs, X_enc, weights=weights)
        self.last_rms_px = rms
        if not ok:
            return None
        dp, _ = pose_disagreement(X, X_enc)
        self._recent.append(dp)
        if len(self._recent) < self._recent.maxlen:
            return None
        return min(self._recent)
