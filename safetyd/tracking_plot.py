"""Top-down plot of tracking: arm, cameras, true paths, tracks with 3-sigma ellipses.

    from safetyd.tracking_plot import plot_top_down
    plot_top_down("topdown.png", cameras=cams, truth={"h1": xy_array},
                  tracks=[(t, tracker.tracks_at(t)) for t in ...], links=arm_links)

matplotlib with the Agg backend (no display needed).  ``ellipse_points`` is
the same ellipse as a polyline, for OpenCV overlays.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from safetyd.types import FloatArray, LinkState, Track, TrackStatus


def ellipse_points(xy: FloatArray, cov: FloatArray, n_sigma: float = 3.0, n: int = 48) -> FloatArray:
    """(n, 2) points of the n_sigma ellipse of a (2, 2) covariance around xy:
    p = xy + n_sigma V sqrt(W) (cos t, sin t), with cov = V W V^T."""
    w, V = np.linalg.eigh(np.asarray(cov, float)[:2, :2])
    t = np.linspace(0.0, 2.0 * math.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (np.asarray(xy, float)[:, None] + n_sigma * V @ (np.sqrt(np.maximum(w, 0.0))[:, None] * circle)).T


def plot_top_down(path: str | Path, *, cameras: Sequence = (), truth: Mapping[str, FloatArray] | None = None,
                  tracks: Iterable[tuple[float, Sequence[Track]]] = (), links: Sequence[LinkState] = (),
                  room_size_m=(10, 10, 3), arm_reach_m: float = 1.3, ellipse_every_s: float = 1.0,
                  title: str = "tracks (colour, 3-sigma ellipses) and true paths (black)") -> Path:
    """Write the plot to ``path`` and return it.

    cameras: FisheyeCamera (or anything with .name and .position_B).
    truth: {person id: (N, 2) true positions}.
    tracks: [(t, tracks at t)] in time order; tentative tracks are not drawn.
    links: arm capsules (LinkState) to draw, e.g. the arm at one instant.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    sx, sy = 0.5 * float(room_size_m[0]), 0.5 * float(room_size_m[1])
    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    ax.add_patch(Rectangle((-sx, -sy), 2 * sx, 2 * sy, fill=False, color="0.4"))
    ax.add_patch(Circle((0.0, 0.0), arm_reach_m, fill=False, linestyle="--", color="0.5", label="arm reach"))
    for link in links:
        ax.plot([link.a[0], link.b[0]], [link.a[1], link.b[1]], color="0.3",
                linewidth=max(1.0, 40 * link.radius), solid_capstyle="round")
    for c in cameras:
        p = c.position_B
        ax.plot(p[0], p[1], "s", color="tab:blue")
        ax.annotate(c.name, (p[0], p[1]), textcoords="offset points", xytext=(4, 4), fontsize=8)
    for k, (pid, xy) in enumerate(sorted((truth or {}).items())):
        xy = np.asarray(xy, float)
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "-", color="k", linewidth=1.2, label="true paths" if k == 0 else None)
            ax.annotate(str(pid), xy[0], fontsize=8)
    cmap = plt.get_cmap("tab10")
    history: dict[int, list[Track]] = {}
    last_ellipse: dict[int, float] = {}
    for t, snap in tracks:
        for tr in snap:
            if tr.status == TrackStatus.TENTATIVE:
                continue
            history.setdefault(tr.id, []).append(tr)
            if t - last_ellipse.get(tr.id, -math.inf) >= ellipse_every_s:
                last_ellipse[tr.id] = t
                e = ellipse_points(tr.xy, tr.cov)
                col = cmap(tr.id % 10)
                ax.plot(e[:, 0], e[:, 1], color=col, linewidth=0.8, alpha=0.7,
                        linestyle=":" if tr.status == TrackStatus.COASTING else "-")
    for tid, trs in sorted(history.items()):
        xy = np.array([tr.xy for tr in trs])
        ax.plot(xy[:, 0], xy[:, 1], ".", color=cmap(tid % 10), markersize=2, label=f"track {tid}")
    ax.set_aspect("equal")
    ax.set_xlim(-sx, sx)
    ax.set_ylim(-sy, sy)
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
