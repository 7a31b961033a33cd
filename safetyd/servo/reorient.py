"""The REORIENT turn, driven by the images: what the daemon sends in REORIENT.

The supervisor decides *that* the arm turns and toward which azimuth (the
target person's), with its caps (``Command.max_joint_speed``: the configured
``interaction.max_joint_speed_dps``, and the TCP speed the SSM scale allows;
``Command.speed_scale``).  This module turns that into the joint-1 velocity
the hardware executes (``Command.joint1_velocity``), by servoing the mark's
azimuths theta in the fisheye images (``safetyd.servo.facing``):

- **frames** (pixel fidelity, a real cell): in each new set of frames the
  mark is found by colour (``safetyd.servo.mark.observe``) near its
  projection from the encoder pose at the frames' capture time, and
  ``facing_velocity`` gives the joint-1 step dq_f that zeroes the image
  errors.  Frames come at 15 fps and the cycle runs at 30 Hz, so between
  frames the step is carried forward with the encoder's *increment* of q1
  (an encoder bias cancels in it):  dq = dq_f - (q1_now - q1_f).
- **model** (no frames: the ``detections`` fidelity, or the mark not seen in
  any camera, or the last frames older than ``max_age_s``): the same law on
  the mark's theta *predicted* from the encoder pose through the camera model
  (``predict_mark_px``), i.e. without the images' independence from a q1
  bias.  ``last_source`` says which one was used.

Then  qdot1 = clip(gain dq, -w_max, w_max),  w_max = min(Command.max_joint_speed,
Command.speed_scale x joint 1's limit), and 0 where it would drive joint 1
further out of its range.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from safetyd.servo.facing import facing_velocity
from safetyd.servo.mark import MarkDetector, observe, predict_mark_px
from safetyd.types import Command, CommandMode


class ReorientServo:
    def __init__(self, cameras, arm, gain: float = 2.0, max_age_s: float = 0.5):
        self.cameras = list(cameras)
        self.arm = arm
        self.gain = float(gain)
        self.max_age_s = float(max_age_s)
        self.detector = MarkDetector()
        self._seen: tuple | None = None           # (stamp, q at the frames, observations per camera)
        self.last_source: str | None = None

    def see(self, frames, history) -> None:
        """Find the mark in the newest frame of each camera (history: the
        daemon's ``safetyd.pose_check.JointHistory``, for the encoder pose at
        the frames' capture time); ``command`` servoes on it."""
        newest = {}
        for f in frames:
            if f.camera not in newest or f.stamp > newest[f.camera].stamp:
                newest[f.camera] = f
        if not newest:
            return
        stamp = max(f.stamp for f in newest.values())
        q = history.at(stamp)
        if q is None:
            return
        mark_B = self.arm.mark_points(q)
        obs = []
        for cam in self.cameras:
            f = newest.get(cam.name)
            obs.append(observe(cam, f.image, mark_B, self.detector)
                       if f is not None and abs(f.stamp - stamp) <= 1e-3 else {})
        self._seen = (stamp, np.asarray(q, dtype=float).copy(), obs)

    def command(self, command: Command, now: float, q) -> Command:
        """``command`` (REORIENT from the supervisor) with ``joint1_velocity`` set;
        any other command unchanged."""
        if command.mode != CommandMode.REORIENT or command.reorient_azimuth is None:
            self._seen = None
            self.last_source = None
            return command
        q = np.asarray(q, dtype=float)
        dq = None
        if self._seen is not None and now - self._seen[0] <= self.max_age_s:
            _, q_f, obs = self._seen
            # dq_f: the q1 step that zeroes the image errors at the frames' time
            fc = facing_velocity(self.cameras, obs, command.reorient_azimuth, self.arm, q_f, math.inf, gain=1.0)
            if fc.ok:
                dq = -fc.azimuth_error - (q[0] - q_f[0])
                self.last_source = "frames"
        if dq is None:
            obs = [predict_mark_px(cam, self.arm.mark_points(q)) for cam in self.cameras]
            fc = facing_velocity(self.cameras, obs, command.reorient_azimuth, self.arm, q, math.inf, gain=1.0)
            dq = -fc.azimuth_error if fc.ok else 0.0
            self.last_source = "model"
        cap = command.speed_scale * float(self.arm.max_velocity[0])
        if command.max_joint_speed is not None:
            cap = min(cap, command.max_joint_speed)
        cap = max(cap, 0.0)
        qdot1 = float(np.clip(self.gain * dq, -cap, cap))
        if not math.isfinite(qdot1):
            raise ValueError(f"joint-1 velocity {qdot1!r} (mark theta error {dq!r}, cap {cap!r})")
        if (q[0] >= self.arm.upper[0] and qdot1 > 0) or (q[0] <= self.arm.lower[0] and qdot1 < 0):
            qdot1 = 0.0
        return replace(command, joint1_velocity=qdot1)
