"""Shared builders for the supervisor's tests (proximity, ssm, health, supervisor, model)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safetyd.config import ZoneConfig
from safetyd.supervisor import SupervisorInputs
from safetyd.types import CameraHealth, JointState, LinkState, Track, TrackStatus
from safetyd.yamlfile import load_yaml

ROOT = Path(__file__).resolve().parents[1]
LINK_R = 0.10        # the test arm: one vertical capsule on the base axis
PERSON_R = 0.25
Z_D = 0.05


def cfg_from(path: str = "zones/lab.yaml", **sections) -> ZoneConfig:
    """The zone file with whole sections replaced or updated: cfg_from(restart={"after_stop": "manual"})."""
    doc = _plain(load_yaml(ROOT / path).data)
    # the machine's logic is tested from the first ready cycle on; the start-up settle has its own test
    doc.setdefault("health", {}).setdefault("startup_settle_s", 0.0)
    for key, val in sections.items():
        if isinstance(val, dict) and isinstance(doc.get(key), dict):
            doc[key] = {**doc[key], **val}
        else:
            doc[key] = val
    return ZoneConfig.model_validate(doc)


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_plain(v) for v in x]
    return x


def pole_link(v_toward_x: float = 0.0, z0: float = 0.3, z1: float = 1.2) -> LinkState:
    """A vertical capsule on the base axis moving along x at the nominal speed."""
    v = np.array([v_toward_x, 0.0, 0.0])
    return LinkState("pole", np.array([0.0, 0.0, z0]), np.array([0.0, 0.0, z1]), LINK_R, v, v.copy())


def person(x: float, y: float = 0.0, *, tid: int = 1, status: TrackStatus = TrackStatus.CONFIRMED,
           v=(0.0, 0.0), speed_toward_arm: float = 0.0, z_d: float = Z_D, stamp: float = 0.0) -> Track:
    return Track(tid, status, stamp, np.array([x, y], dtype=float), np.array(v, dtype=float), np.eye(4) * 0.01,
                 speed_toward_arm, z_d, PERSON_R, 1.8)


def x_for_separation(S: float) -> float:
    """Person x on the +x axis giving separation S from the pole (S = d + Z_d)."""
    return S + LINK_R + PERSON_R


def inputs(cfg: ZoneConfig, now: float, tracks=(), *, links=None, seq: int | None = None, cams=None,
           stamps=None, joints="ok", pose_error_m=None, latency_s: float = 0.0, overrun: bool = False,
           reset: bool = False, internal_error=None, nominal="given", unseen=(),
           pose_checks_since: float | None = None) -> SupervisorInputs:
    """Healthy inputs at time now unless told otherwise.

    cams: {name: CameraHealth | None} overrides; stamps: {name: stamp | None} overrides.
    """
    seq = (int(round(now * 1000)) if now == now else 0) if seq is None else seq
    ch = {c.name: CameraHealth(c.name, now, seq, True) for c in cfg.cameras}
    st = {c.name: now for c in cfg.cameras}
    ch.update(cams or {})
    st.update(stamps or {})
    if joints == "ok":
        q = np.zeros(7)
        js = JointState(now, q, q.copy(), None if nominal is None else q.copy())
    else:
        js = joints
    return SupervisorInputs(now, tuple(tracks), tuple(links if links is not None else (pole_link(),)), ch, st, js,
                            pose_error_m, latency_s, overrun, reset, internal_error, tuple(unseen), pose_checks_since)
