"""Report folders of a replayed run: result.json, plots, frames, animation, summary.

Pictures where a person would rather look than read: a timeline (state,
speed scale, separation against S_p), a top-down plot of the cell with the
true paths and the tracks' uncertainty, annotated fisheye frames with their
panoramas, and an animation of the run.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from safetyd.types import State

STATE_COLOURS = {"STARTUP": "#9e9e9e", "RUN": "#2e7d32", "SLOW": "#f9a825", "REORIENT": "#1565c0",
                 "STOP": "#c62828", "FAULT": "#6a1b9a"}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def timeline_plot(result, path: Path) -> Path:
    """State, commanded speed scale and separation (true and as the daemon
    saw it) against the protective and warning distances, over time."""
    plt = _plt()
    t = np.array([s.t for s in result.samples])
    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True, gridspec_kw={"height_ratios": [1, 1, 2]})
    names = [st.name for st in State]
    for name in names:
        m = np.array([s.state == name for s in result.samples])
        if m.any():
            ax[0].fill_between(t, 0, 1, where=m, step="post", color=STATE_COLOURS[name], label=name, linewidth=0)
    ax[0].set_yticks([])
    ax[0].legend(loc="upper right", ncol=6, fontsize=8)
    ax[0].set_title(f"{result.scenario} (seed {result.seed}, {result.fidelity}) - "
                    f"{'PASS' if result.passed else 'FAIL'}")
    ax[1].step(t, [s.speed_scale for s in result.samples], where="post", color="k")
    ax[1].set_ylabel("speed scale")
    ax[1].set_ylim(-0.05, 1.05)
    sep_true = np.array([s.min_separation_m for s in result.samples], float)
    sep_seen = np.array([c.separation_m for c in result.cycles], float) if result.cycles else None
    sp = np.array([c.protective_distance_m for c in result.cycles], float) if result.cycles else None
    warn = np.array([c.warning_distance_m for c in result.cycles], float) if result.cycles else None
    cap = 6.0
    ax[2].plot(t, np.minimum(sep_true, cap), label="true separation", color="k")
    if sep_seen is not None and len(sep_seen) == len(t):
        ax[2].plot(t, np.minimum(sep_seen, cap), label="separation seen (tracks, inflated by Z_d)", color="tab:blue")
        ax[2].plot(t, np.minimum(sp, cap), label="S_p (current speed)", color="tab:red", linestyle="--")
        ax[2].plot(t, np.minimum(warn, cap), label="warning distance", color="tab:orange", linestyle=":")
    ax[2].axhline(result.s_min_m if hasattr(result, "s_min_m") else 0.12, color="tab:purple", linewidth=0.8,
                  label="S_min = C + Z_r")
    ax[2].set_ylabel("m (capped at 6)")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper right", fontsize=8)
    ax[2].set_ylim(0, cap)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def topdown_plot(result, cfg, path: Path) -> Path:
    """The cell from above: arm, cameras, true paths, tracks with 3-sigma
    ellipses (safetyd.tracking_plot)."""
    from safetyd.arm_model import ArmModel
    from safetyd.camera import FisheyeCamera
    from safetyd.tracking_plot import plot_top_down

    arm = ArmModel.load(cfg.robot.model)
    ids = sorted({k for s in result.samples for k in s.person_xy})
    truth = {pid: np.array([s.person_xy[pid] for s in result.samples if pid in s.person_xy]) for pid in ids}
    mid = result.cycles[len(result.cycles) // 2] if result.cycles else None
    links = arm.link_states(mid.joints.positions, np.zeros(arm.n)) if mid is not None and mid.joints is not None else ()
    return plot_top_down(path, cameras=[FisheyeCamera.from_config(c) for c in cfg.cameras], truth=truth,
                         tracks=[(c.now, c.tracks) for c in result.cycles], links=links,
                         room_size_m=cfg.room_size_m,
                         title=f"{result.scenario}: tracks (colour, 3-sigma ellipses), true paths (black), arm mid-run")


def _topdown_frame(cfg, arm, sample, cycle, size=480) -> np.ndarray:
    """One animation frame drawn with OpenCV (fast): arm, people, tracks, state."""
    img = np.full((size, size, 3), 250, np.uint8)
    half = max(cfg.room_size_m[0], cfg.room_size_m[1]) / 2
    k = size / (2 * half)

    def px(x, y):
        return int(round(size / 2 - y * k)), int(round(size / 2 - x * k))   # x up, y left on screen

    for g in np.arange(-half, half + 1e-9, 1.0):
        cv2.line(img, px(g, -half), px(g, half), (225, 225, 225), 1)
        cv2.line(img, px(-half, g), px(half, g), (225, 225, 225), 1)
    if cycle.joints is not None:
        for l in arm.link_states(cycle.joints.positions, np.zeros(arm.n)):
            cv2.line(img, px(*l.a[:2]), px(*l.b[:2]), (90, 90, 90), max(2, int(2 * l.radius * k)))
    for pid, xy in sample.person_xy.items():
        cv2.circle(img, px(*xy), max(3, int(0.22 * k)), (40, 40, 200), -1)
    for tr in cycle.tracks:
        if tr.status.value == "tentative":
            continue
        cv2.circle(img, px(*tr.xy), max(3, int((tr.radius_m + tr.z_d) * k)), (200, 120, 30), 1)
        cv2.putText(img, str(tr.id), px(tr.xy[0] + 0.3, tr.xy[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (200, 120, 30), 1)
    col = tuple(int(STATE_COLOURS[sample.state][i:i + 2], 16) for i in (5, 3, 1))
    cv2.rectangle(img, (0, 0), (size, 26), col, -1)
    cv2.putText(img, f"t={sample.t:5.2f}s  {sample.state}  scale {sample.speed_scale:.2f}  "
                f"sep {min(sample.min_separation_m, 99):.2f} m", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (255, 255, 255), 1)
    return img


def animation(result, cfg, path: Path, fps: float = 8.0) -> Path:
    import imageio.v2 as imageio

    from safetyd.arm_model import ArmModel

    arm = ArmModel.load(cfg.robot.model)
    if not result.samples:
        return path
    dt = result.samples[1].t - result.samples[0].t if len(result.samples) > 1 else 1.0
    step = max(1, int(round(1.0 / (fps * dt))))
    frames = [cv2.cvtColor(_topdown_frame(cfg, arm, s, c), cv2.COLOR_BGR2RGB)
              for s, c in list(zip(result.samples, result.cycles))[::step]]
    imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    return path


def camera_frames(result, out: Path) -> list[Path]:
    """Write the annotated fisheye frames, their panoramas and the pattern
    strips that the replay kept (pixel fidelity only)."""
    written = []
    for t, per_cam in sorted(result.snapshots.items()):
        for name, images in per_cam.items():
            for kind, img in images.items():
                if img is None or img.size == 0:
                    continue
                p = out / f"t{t:05.1f}_{name}_{kind}.png"
                cv2.imwrite(str(p), img)
                written.append(p)
    return written


def fmt_value(v) -> str:
    """A metric or expectation value for people: '-' for none, 3 decimals for floats."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def write_report(result, cfg, out: str | Path) -> Path:
    """Write the whole report folder; returns the summary's path."""
    out = Path(out)
    (out / "frames").mkdir(parents=True, exist_ok=True)
    result.write(out)
    timeline_plot(result, out / "timeline.png")
    topdown_plot(result, cfg, out / "topdown.png")
    animation(result, cfg, out / "animation.gif")
    frames = camera_frames(result, out / "frames")
    lines = [f"# {result.scenario} - {'PASS' if result.passed else 'FAIL'}", "",
             f"seed {result.seed}, fidelity {result.fidelity}", "", "## Expectations", "",
             "| expectation | value | |", "|---|---|---|"]
    lines += [f"| {e['expect']} | {fmt_value(e['value'])} | {'pass' if e['passed'] else '**FAIL**'} |" for e in result.expectations]
    lines += ["", "## Metrics (against the simulator's ground truth)", "", "| metric | value |", "|---|---|"]
    lines += [f"| {k} | {fmt_value(v)} |" for k, v in result.metrics.items()]
    lines += ["", "## Timeline", "", "![timeline](timeline.png)", "", "## Top-down", "", "![top-down](topdown.png)",
              "", "![animation](animation.gif)", "", "## Transitions", "", "| t (s) | from | to | reason |", "|---|---|---|---|"]
    lines += [f"| {tr['t']:.2f} | {tr['from']} | {tr['to']} | {tr['reason']} |" for tr in result.transitions]
    if frames:
        lines += ["", "## Camera frames", ""]
        lines += [f"![{p.stem}](frames/{p.name})" for p in frames]
    summary = out / "summary.md"
    summary.write_text("\n".join(lines) + "\n")
    return summary
