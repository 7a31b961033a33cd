"""A zone file's camera coverage: which floor no ready camera sees, with
every camera up and with each one down (``safetyd check --coverage DIR``).

For the integrator laying out cameras: the same ``UnseenSpace`` the daemon
runs (docs/supervisor.md, "Unseen space"), evaluated at one arm pose with
nobody in the room, after its first look (a flood fill from outside: every
shadow that opens to the outside counts as possibly occupied).  Where that
floor comes within the warning distance of the arm, the arm slows or stops
while that camera is down; if it does with every camera up, the layout has a
blind spot.

Seen is not yet ranged.  Where one camera alone sees a person, or two see
them along the line through both (the lab's x axis, the door's), the
cameras' azimuths do not fix how far away the person is: the range then
rests on the height prior (and, near the arm, on the blob's width), which
reads a child metres too far (README, Known limits).  Each case also reports
that floor: the seen cells where the azimuths of the cameras that see them
place a person no better than RANGE_SIGMA_M (one standard deviation in the
worst direction, with the localiser's ``tracking.bearing_sigma_deg``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from safetyd.arm_model import ArmModel
from safetyd.camera.fisheye import FisheyeCamera
from safetyd.config import ZoneConfig
from safetyd.types import FloatArray
from safetyd.unseen_space import UnseenSpace


RANGE_SIGMA_M = 0.5             # a seen cell whose azimuth-only position sigma is larger is "not ranged"


@dataclass(frozen=True)
class CoverageCase:
    name: str                    # "all cameras" or "<camera> down"
    ready: tuple[str, ...]
    unseen_xy: FloatArray        # (K, 2) centres of the possibly occupied watched cells
    arm_xy: FloatArray           # (A, 2) cells the arm fills
    nearest_m: float             # distance of the nearest unseen cell from the base axis (inf: none)
    unranged_xy: FloatArray      # (M, 2) seen cells the ready cameras' azimuths do not range (RANGE_SIGMA_M)
    ranged_fraction: float       # of the seen watched floor, the share they do range (nan: nothing seen)

    @property
    def nearest_unranged_m(self) -> float:
        """Distance of the nearest unranged seen cell from the base axis (inf: none)."""
        xy = self.unranged_xy
        return float(np.hypot(xy[:, 0], xy[:, 1]).min()) if len(xy) else math.inf


def azimuth_range_sigma(cell_xy: FloatArray, camera_xy: FloatArray, seen: np.ndarray, sigma_rad: float
                        ) -> FloatArray:
    """(W,) one standard deviation, in the worst direction on the floor, of a
    person's position from the azimuths alone of the cameras that see them:
    camera k's azimuth constrains the position across its sight line with
    sigma d_k sigma_rad (d_k the floor distance), so the information is
    sum_k (I - u_k u_k^T) / (d_k sigma_rad)^2 and the sigma 1/sqrt of its
    smaller eigenvalue (inf with one camera, or two on one line).
    cell_xy (W, 2), camera_xy (K, 2), seen (K, W)."""
    d = cell_xy[None, :, :] - camera_xy[:, None, :]                     # (K, W, 2)
    dist = np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9)
    u = d / dist[..., None]
    w = seen / (dist * sigma_rad) ** 2                                  # (K, W)
    a = (w * (1.0 - u[..., 0] ** 2)).sum(axis=0)
    c = (w * (1.0 - u[..., 1] ** 2)).sum(axis=0)
    b = (w * (-u[..., 0] * u[..., 1])).sum(axis=0)
    lam = 0.5 * (a + c) - np.sqrt((0.5 * (a - c)) ** 2 + b ** 2)
    with np.errstate(divide="ignore"):
        return np.where(lam > 1e-12 * np.maximum(a + c, 1e-300), 1.0 / np.sqrt(np.maximum(lam, 1e-300)), np.inf)


def coverage_cases(cfg: ZoneConfig, q_deg=None) -> list[CoverageCase]:
    """Every camera up, then each required-or-not camera down, at joint angles q_deg (default: zero)."""
    arm = ArmModel.load(cfg.robot.model)
    cams = [FisheyeCamera.from_config(c) for c in cfg.cameras]
    q = np.radians(np.zeros(arm.n) if q_deg is None else np.asarray(q_deg, float).ravel())
    if len(q) != arm.n:
        raise ValueError(f"expected {arm.n} joint angles for {cfg.robot.model}, got {len(q)}")
    links = arm.link_states(q, np.zeros(len(q)))
    cov, tr = cfg.coverage, cfg.tracking
    names = [c.name for c in cams]
    by_name = {c.name: c for c in cams}
    out = []
    for down in [None] + names:
        u = UnseenSpace(cams, tr.person_height_m, tr.person_radius_m, tr.coast_reach_speed_mps,
                        watch_radius_m=cov.watch_radius_m, cell_m=cov.cell_m, min_clear_points=cov.min_clear_points)
        ready = tuple(n for n in names if n != down)
        u.update(0.0, links, ready)
        xy = u.occupied_xy()
        a, b, r = u._occluders(links, [])
        arm_cells = u._xy[u._w][u._inside_arm(a, b, r - u.margin)]
        near = float(np.hypot(xy[:, 0], xy[:, 1]).min()) if len(xy) else math.inf
        seen = u.seen_by_each(links, ready)                               # (len(ready), W)
        cam_xy = np.array([by_name[n].position_B[:2] for n in ready], float).reshape(-1, 2)
        sigma = azimuth_range_sigma(u.watched_xy, cam_xy, seen, math.radians(tr.bearing_sigma_deg))
        any_seen = seen.any(axis=0)
        unranged = any_seen & ~(sigma <= RANGE_SIGMA_M)
        frac = float((any_seen & ~unranged).sum() / any_seen.sum()) if any_seen.any() else math.nan
        out.append(CoverageCase("all cameras" if down is None else f"{down} down", ready, xy, arm_cells, near,
                                u.watched_xy[unranged], frac))
    return out


def blind_cameras(cfg: ZoneConfig, q_deg=None) -> list[int]:
    """Indices of the cameras that see none of the watched floor (by the unseen-space test: a standing
    person's axis in clear view past the arm at q_deg), each on its own: such a camera never helps."""
    arm = ArmModel.load(cfg.robot.model)
    cams = [FisheyeCamera.from_config(c) for c in cfg.cameras]
    q = np.radians(np.zeros(arm.n) if q_deg is None else np.asarray(q_deg, float).ravel())
    links = arm.link_states(q, np.zeros(len(q)))
    cov, tr = cfg.coverage, cfg.tracking
    u = UnseenSpace(cams, tr.person_height_m, tr.person_radius_m, tr.coast_reach_speed_mps,
                    watch_radius_m=cov.watch_radius_m, cell_m=cov.cell_m, min_clear_points=cov.min_clear_points)
    seen = u.seen_by_each(links, [c.name for c in cams])
    return [i for i in range(len(cams)) if not seen[i].any()]


def describe(case: CoverageCase, watch_radius_m: float) -> str:
    if not math.isfinite(case.nearest_m):
        seen = f"{case.name}: every place within {watch_radius_m:g} m is seen"
    else:
        seen = (f"{case.name}: floor no ready camera sees from {case.nearest_m:.2f} m of the base axis "
                f"({len(case.unseen_xy)} cells); the arm slows or stops while it is near")
    if not math.isfinite(case.ranged_fraction):
        return seen
    if not len(case.unranged_xy):
        return seen + f"; two cameras' azimuths range all of the seen floor (within {RANGE_SIGMA_M:g} m)"
    if len(case.ready) < 2:
        return seen + "; with one camera the range rests on the height prior and the blob's width everywhere"
    return (seen + f"; two cameras' azimuths range {100 * case.ranged_fraction:.0f} % of the seen floor (within "
            f"{RANGE_SIGMA_M:g} m); elsewhere, from {case.nearest_unranged_m:.2f} m of the base axis, the range "
            f"rests on the height prior and the blob's width")


def plot(cases: list[CoverageCase], cfg: ZoneConfig, path: Path) -> Path:
    """One top-down panel per case: unseen floor, the arm's floor, the cameras, the watched disc."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(cases)
    cols = min(n, 3)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    R = cfg.coverage.watch_radius_m
    cell = cfg.coverage.cell_m
    for ax, case in zip(axes.ravel(), cases):
        ax.add_patch(plt.Circle((0, 0), R, fill=False, ls="--", lw=0.8, color="0.5"))
        if len(case.unseen_xy):
            ax.scatter(case.unseen_xy[:, 0], case.unseen_xy[:, 1], s=(72 * cell * 2.2) ** 2 / 4, marker="s",
                       color="tab:red", lw=0, label="no ready camera sees")
        if len(case.unranged_xy):
            ax.scatter(case.unranged_xy[:, 0], case.unranged_xy[:, 1], s=(72 * cell * 2.2) ** 2 / 4, marker="s",
                       color="tab:orange", alpha=0.55, lw=0, label="seen, not ranged by two cameras' azimuths")
        if len(case.arm_xy):
            ax.scatter(case.arm_xy[:, 0], case.arm_xy[:, 1], s=(72 * cell * 2.2) ** 2 / 4, marker="s",
                       color="0.3", lw=0, label="the arm")
        for c in cfg.cameras:
            up = c.name in case.ready
            ax.plot(c.position_m[0], c.position_m[1], "^" if up else "x", color="tab:blue" if up else "k", ms=8)
            ax.annotate(c.name, (c.position_m[0], c.position_m[1]), textcoords="offset points", xytext=(4, 4),
                        fontsize=7)
        near = "nothing unseen" if not math.isfinite(case.nearest_m) else f"unseen from {case.nearest_m:.2f} m"
        ax.set_title(f"{case.name}: {near}", fontsize=9)
        ax.set_xlim(-R - 0.3, R + 0.3)
        ax.set_ylim(-R - 0.3, R + 0.3)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    for ax in axes.ravel()[1:n]:
        h, l = ax.get_legend_handles_labels()
        for hh, ll in zip(h, l):
            if ll not in labels:
                handles.append(hh)
                labels.append(ll)
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.suptitle("camera coverage at the arm's pose, nobody in the room (safetyd check --coverage)", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.95))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
