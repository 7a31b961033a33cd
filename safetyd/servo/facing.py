"""Turn the arm about its vertical axis to face a person (the paper's Fig. 11;
what the supervisor's REORIENT state drives).

Only joint 1 moves, so only the mark's azimuths theta in the images are
servoed (the paper: "since only two feature values are available (r, theta),
the motion of the arm is restricted to a rotation about a vertical axis").

Goal features.  Turning joint 1 carries every mark point p_i around the
joint-1 axis on a horizontal circle whose radius and height do not depend on
q1.  The arm faces the person when its tool azimuth psi_T (about the joint-1
axis) equals the person's azimuth psi_P; the mark point then sits at

    p_i* = Rz(psi_P - psi_T) p_i          (rotation about the joint-1 axis)

and camera c should see it at azimuth theta_i* = azimuth of p_i* in c.  The
encoder's q1 cancels out of p_i* (an offset b in q1 rotates both p_i and
psi_T by b), so a biased joint-1 encoder does not bias the goal; with the
camera on the joint-1 axis theta_i* is simply psi_P (the paper's one-camera
case).

Law (1-D visual servoing over every visible point of every camera):

    e_i   = wrap(theta_i - theta_i*)                       observed minus goal
    j_i   = d theta_i / d q1 = L_theta,v(p_i) R_CB (z1 x (p_i - o1))
    qdot1 = -lambda (sum j_i e_i) / (sum j_i^2),   clipped to [-w_max, w_max]

and never further out of joint 1's range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from safetyd import geometry
from safetyd.geometry import wrap_angle
from safetyd.servo import interaction
from safetyd.types import FloatArray


@dataclass(frozen=True)
class FacingCommand:
    qdot1: float                # rad/s, joint-1 velocity command (|qdot1| <= max speed)
    theta_error: float          # rad, RMS of the wrapped image azimuth errors e_i
    azimuth_error: float        # rad, estimated psi_T - psi_P from the images: -(sum j e)/(sum j^2)
    points: int                 # mark observations used
    ok: bool                    # False: nothing seen, or the mark is on the joint-1 axis


def tool_azimuth(X_BT: FloatArray, o1: FloatArray) -> float:
    """Azimuth (rad) of the tool point about a vertical axis through o1."""
    d = X_BT[:3, 3] - o1
    return math.atan2(d[1], d[0])


def facing_velocity(cameras: Sequence, observations: Sequence[Mapping[str, FloatArray]],
                    person_azimuth: float, arm, q, max_speed: float, gain: float = 2.0,
                    ) -> FacingCommand:
    """Joint-1 velocity that turns the arm to face ``person_azimuth`` (rad,
    base frame, about the joint-1 axis).

    cameras: FisheyeCamera list; observations[c]: {mark point name: (col, row)}
    found in camera c's frame; arm: safetyd.arm_model.ArmModel; q: (n,) joint
    positions from the encoders (for depths, Jacobians and the q1-invariant
    geometry); max_speed: rad/s cap (already the min of the configured speed
    and the SSM scale times the joint limit)."""
    q = np.asarray(q, dtype=float)
    o1, z1 = arm.joint_frames(q)[0]
    mark_B = arm.mark_points(q)
    psi_T = tool_azimuth(arm.tool_pose(q), o1)
    # p_i* = Rz(psi_P - psi_T) p_i about the joint-1 axis
    dpsi = wrap_angle(person_azimuth - psi_T)
    Rz = geometry.pose(geometry.rot_rpy(0.0, 0.0, dpsi), np.zeros(3))
    js, es = [], []
    for cam, ob in zip(cameras, observations):
        R_CB = cam.X_CB[:3, :3]
        for name, px in ob.items():
            if name not in mark_B:
                continue
            p = mark_B[name]
            p_star = o1 + geometry.transform_points(Rz, p - o1)
            theta_star = float(cam.bearing_base(p_star[None])[0][0])
            theta, _ = cam.pixel_to_bearing(np.asarray(px, dtype=float))
            p_C = geometry.transform_points(cam.X_CB, p[None])
            a, t, rho = interaction.spherical(p_C)
            L = interaction.interaction_rtheta(np.stack([a, t], axis=1), rho)[0, 1, :3]
            if not np.all(np.isfinite(L)):
                continue
            # j_i = L_theta,v R_CB (z1 x (p_i - o1))
            js.append(float(L @ (R_CB @ np.cross(z1, p - o1))))
            # e_i = wrap(theta_i - theta_i*)
            es.append(float(wrap_angle(float(theta) - theta_star)))
    if not js:
        return FacingCommand(0.0, float("nan"), float("nan"), 0, False)
    j, e = np.array(js), np.array(es)
    jj = float(j @ j)
    if jj < 1e-6:
        return FacingCommand(0.0, float(np.sqrt(np.mean(e * e))), float("nan"), len(js), False)
    dq = -float(j @ e) / jj                  # the q1 step that zeroes the errors (least squares)
    # qdot1 = -lambda (sum j e)/(sum j^2), capped
    qdot1 = float(np.clip(gain * dq, -max_speed, max_speed))
    if (q[0] >= arm.upper[0] and qdot1 > 0) or (q[0] <= arm.lower[0] and qdot1 < 0):
        qdot1 = 0.0
    return FacingCommand(qdot1, float(np.sqrt(np.mean(e * e))), -dq, len(js), True)
