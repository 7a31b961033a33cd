"""Injected faults: what each kind does to frames and encoder readings.

Camera faults (``camera`` None means every camera):
- dropout:  no frames are delivered while active (the sequence numbers of the
            missed frames are skipped, as a real driver's counter would be).
- freeze:   the last frame delivered before the fault is delivered again at
            every frame time, with the *same* image, the *same* seq and the
            *same* stamp (a hung driver re-publishing its last buffer); the
            daemon's freshness/freeze checks see stamps that stop advancing.
- noise:    heavy Gaussian noise added (sigma = value_deg grey levels, 40 if 0).
- blackout: the image is black (masked lens / unplugged sensor), stamps advance.
Encoder fault:
- encoder_bias: joint ``joint`` (1-based) reads ``value_deg`` more than it is;
            the true arm is unaffected.
"""

from __future__ import annotations

import math

import numpy as np

from sim.spec import CAMERA_FAULTS, FAULT_KINDS

DEFAULT_NOISE_SIGMA = 40.0


def validate_faults(faults, camera_names, n_joints: int) -> None:
    for f in faults:
        if f.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {f.kind!r} (known: {', '.join(FAULT_KINDS)})")
        if f.kind in CAMERA_FAULTS and f.camera is not None and f.camera not in camera_names:
            raise ValueError(f"fault {f.kind} at t={f.t}: unknown camera {f.camera!r}")
        if f.kind == "encoder_bias" and (f.joint is None or not 1 <= f.joint <= n_joints):
            raise ValueError(f"fault encoder_bias at t={f.t}: joint must be 1..{n_joints}, got {f.joint}")


class Faults:
    def __init__(self, faults, camera_names, n_joints: int):
        validate_faults(faults, camera_names, n_joints)
        self.faults = tuple(faults)
        self.n_joints = n_joints

    def camera_faults(self, camera: str, t: float) -> set[str]:
        """Kinds active on ``camera`` at t."""
        return {f.kind for f in self.faults
                if f.kind in CAMERA_FAULTS and (f.camera is None or f.camera == camera) and f.active(t)}

    def noise_sigma(self, camera: str, t: float) -> float:
        s = 0.0
        for f in self.faults:
            if f.kind == "noise" and (f.camera is None or f.camera == camera) and f.active(t):
                s = max(s, f.value_deg if f.value_deg > 0 else DEFAULT_NOISE_SIGMA)
        return s

    def encoder_bias(self, t: float) -> np.ndarray:
        """(n,) rad added to the reported joint positions at t."""
        b = np.zeros(self.n_joints)
        for f in self.faults:
            if f.kind == "encoder_bias" and f.active(t):
                b[f.joint - 1] += math.radians(f.value_deg)
        return b
