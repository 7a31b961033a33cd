"""The paper's figures 3-9 from experiment results (matplotlib, Agg backend).

- fig3_uv_image.png, fig4_rtheta_image.png: image trajectories in the left and right cameras
- fig5_path.png: 3-D path of E for both feature sets, with the cameras and the straight line
- fig6_uv_error.png, fig7_rtheta_error.png: feature errors
- fig8_uv_screw.png, fig9_rtheta_screw.png: kinematic screw, linear (left) and angular (right)
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from safetyd.servo.experiment import ExperimentResult  # noqa: E402

_NAMES = {"uv": "(u, v)", "rtheta": "(r, θ)"}
_FIG_IMAGE = {"uv": "fig3_uv_image.png", "rtheta": "fig4_rtheta_image.png"}
_FIG_ERROR = {"uv": "fig6_uv_error.png", "rtheta": "fig7_rtheta_error.png"}
_FIG_SCREW = {"uv": "fig8_uv_screw.png", "rtheta": "fig9_rtheta_screw.png"}


def image_trajectories(res: ExperimentResult, path: Path) -> Path:
    """Image trajectories of every point in both cameras (pixels from the principal point)."""
    R = res.config.radius_px
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    for c, (ax, name) in enumerate(zip(axes, ("left", "right"))):
        ax.add_patch(plt.Circle((0, 0), R, fill=False, color="0.6", lw=0.8))
        ax.add_patch(plt.Circle((0, 0), R * res.config.fov / math.pi, fill=False, color="0.8", lw=0.8, ls="--"))
        for i in range(res.image_px.shape[2]):
            uv = res.image_px[:, c, i]
            ax.plot(uv[:, 0], uv[:, 1], lw=1.2)
            ax.plot(*uv[0], "o", color="k", ms=3)
            ax.plot(*uv[-1], "x", color="r", ms=5)
        ax.set_xlim(-R * 1.1, R * 1.1)
        ax.set_ylim(R * 1.1, -R * 1.1)           # image rows grow downward
        ax.set_aspect("equal")
        ax.set_title(f"{name} camera")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    fig.suptitle(f"{_NAMES[res.config.features]} features: image trajectories (o start, x end)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def path_3d(results: dict[str, ExperimentResult], path: Path) -> Path:
    """E's 3-D path for each feature set (uv blue, rtheta red), the cameras and the straight line."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    colours = {"uv": "tab:blue", "rtheta": "tab:red"}
    any_res = next(iter(results.values()))
    a, b = any_res.config.start()[:3, 3], any_res.config.goal()[:3, 3]
    ax.plot(*np.stack([a, b]).T, color="0.5", ls="--", label="straight line")
    for kind, res in results.items():
        p = res.path
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colours[kind],
                label=f"{_NAMES[kind]}: max deviation {res.max_deviation:.2f} m")
    for X in any_res.config.cameras():
        o = X[:3, 3]
        for k, col in enumerate(("r", "g", "b")):
            ax.plot(*np.stack([o, o + 0.25 * X[:3, k]]).T, color=col)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"End-effector path, H = {any_res.config.height:g} m")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def feature_errors(res: ExperimentResult, path: Path) -> Path:
    """Every feature error against time; (r, theta): r and theta on separate axes."""
    kind = res.config.features
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    labels = ("u", "v") if kind == "uv" else ("r", "θ (rad)")
    unit = "" if res.config.k == 1.0 else " (px)"
    for j, ax in enumerate(axes):
        cols = np.arange(j, res.e.shape[1], 2)
        for c in cols:
            ax.plot(res.t, res.e[:, c], lw=1.0, color="tab:blue" if res.camera[c] == 0 else "tab:orange")
        ax.set_title(f"{labels[j]} error{unit if j == 0 or kind == 'uv' else ''} (blue left, orange right)")
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{_NAMES[kind]} features: error")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def kinematic_screw(res: ExperimentResult, path: Path) -> Path:
    """Linear (left) and angular (right) velocity of E (body twist)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    for k, name in enumerate(("x", "y", "z")):
        axes[0].plot(res.t, res.V[:, k], label=f"v{name}")
        axes[1].plot(res.t, res.V[:, 3 + k], label=f"ω{name}")
    axes[0].set_ylabel("m/s")
    axes[1].set_ylabel("rad/s")
    for ax in axes:
        ax.set_xlabel("t (s)")
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(f"{_NAMES[res.config.features]} features: kinematic screw")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_all(results: dict[str, ExperimentResult], out: Path) -> list[Path]:
    """Every figure for the feature sets in results; returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for kind, res in results.items():
        files.append(image_trajectories(res, out / _FIG_IMAGE[kind]))
        files.append(feature_errors(res, out / _FIG_ERROR[kind]))
        files.append(kinematic_screw(res, out / _FIG_SCREW[kind]))
    files.append(path_3d(results, out / "fig5_path.png"))
    return files
