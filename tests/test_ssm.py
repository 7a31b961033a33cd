"""SSM: S_p terms, the braking model, the closed-form speed scale, and the worked example of docs/supervisor.md."""

from __future__ import annotations

import numpy as np
import pytest

from helpers_supervisor import Z_D, cfg_from, person, pole_link, x_for_separation
from safetyd import proximity, ssm

P = ssm.SsmParams.from_config(cfg_from())       # zones/lab.yaml: T_r 0.10, T_s 0.30, S_s 0.20, C 0.10, Z_r 0.02


def scale(S, v_h=1.6, v_r1=0.0, T_r=0.10, Z_d=0.05, p=P):
    return float(ssm.max_speed_scale(p, np.array([S]), np.array([v_h]), np.array([v_r1]), T_r, np.array([Z_d]))[0])


def test_worked_example_of_the_docs():
    # docs/supervisor.md, "Worked example": lab.yaml, 50 ms latency, Z_d 0.08 m, link closing at 0.5 m/s, S = 0.90 m
    T_r = 0.10 + 0.05
    assert ssm.protective_distance(P, 0.0, 1.6, 0.5, T_r, 0.08) == pytest.approx(0.440)   # K
    assert ssm.protective_distance(P, 1.0, 1.6, 0.5, T_r, 0.08) == pytest.approx(1.195)   # S_p(1)
    s = scale(0.90, v_h=1.6, v_r1=0.5, T_r=T_r, Z_d=0.08)
    assert s == pytest.approx(0.66802, abs=1e-5)
    t = ssm.terms(P, s, 1.6, 0.5, T_r, 0.08, 0.90)
    assert t["T_s"] == pytest.approx(0.20041, abs=1e-5)
    assert t["S_s"] == pytest.approx(0.08925, abs=1e-5)
    assert t["v_r"] == pytest.approx(0.33401, abs=1e-5)
    assert t["S_p"] == pytest.approx(0.90, abs=1e-9)           # the arm runs exactly at the limit
    # warning distance = S_p(1) + warning margin 1.0
    assert ssm.protective_distance(P, 1.0, 1.6, 0.5, T_r, 0.08) + P.warning_margin_m == pytest.approx(2.195)


def test_protective_distance_is_the_sum_of_its_terms():
    t = ssm.terms(P, 0.4, 1.9, 0.8, 0.13, 0.06, 1.0)
    total = t["v_h"] * (t["T_r"] + t["T_s"]) + t["v_r"] * t["T_r"] + t["S_s"] + t["C"] + t["Z_d"] + t["Z_r"]
    assert t["S_p"] == pytest.approx(total)
    assert t["S_p"] == pytest.approx(float(ssm.protective_distance(P, 0.4, 1.9, 0.8, 0.13, 0.06)))


def test_braking_stopping_time_grows_linearly_and_distance_quadratically_with_speed():
    half = ssm.terms(P, 0.5, 1.6, 0.0, 0.1, 0.05, 1.0)
    full = ssm.terms(P, 1.0, 1.6, 0.0, 0.1, 0.05, 1.0)
    assert full["T_s"] == pytest.approx(0.30) and half["T_s"] == pytest.approx(0.15)
    assert full["S_s"] == pytest.approx(0.20) and half["S_s"] == pytest.approx(0.05)


def test_speed_scale_is_the_root_where_it_is_below_one():
    for S in np.linspace(0.3, 1.3, 21):
        s = scale(S, v_r1=0.6)
        if 0.0 < s < 1.0:
            assert float(ssm.protective_distance(P, s, 1.6, 0.6, 0.10, 0.05)) == pytest.approx(S, abs=1e-12)
        # never above what the separation allows
        assert float(ssm.protective_distance(P, s, 1.6, 0.6, 0.10, 0.05)) <= S + 1e-12 or s == 0.0


def test_no_safe_speed_at_or_inside_the_stopped_protective_distance():
    K = float(ssm.protective_distance(P, 0.0, 1.6, 0.6, 0.10, 0.05))      # 0.16 + 0.10 + 0.05 + 0.02
    assert K == pytest.approx(0.33)
    assert scale(K, v_r1=0.6) == 0.0
    assert scale(K - 0.1, v_r1=0.6) == 0.0
    assert scale(0.0, v_r1=0.6) == 0.0
    assert scale(K + 1e-3, v_r1=0.6) > 0.0


def test_speed_scale_is_one_beyond_full_speed_protective_distance_and_monotonic():
    S_p1 = float(ssm.protective_distance(P, 1.0, 1.6, 0.6, 0.10, 0.05))
    assert scale(S_p1, v_r1=0.6) == pytest.approx(1.0)
    assert scale(S_p1 + 2.0, v_r1=0.6) == 1.0
    ss = [scale(S, v_r1=0.6) for S in np.linspace(0, 2, 200)]
    assert all(b >= a for a, b in zip(ss, ss[1:]))


def test_closed_form_holds_without_braking_distance_and_without_any_speed_term():
    p = ssm.SsmParams(1.6, 0.1, 0.3, 0.0, 0.1, 0.02, 1.0, 1.0)            # S_s1 = 0: linear, s = (S - K) / B
    K = 1.6 * 0.1 + 0.1 + 0.05 + 0.02
    B = 1.6 * 0.3 + 0.5 * 0.1
    assert scale(K + 0.2, v_r1=0.5, p=p) == pytest.approx(0.2 / B)
    p0 = ssm.SsmParams(0.0, 0.1, 0.0, 0.0, 0.1, 0.02, 1.0, 1.0)           # nothing depends on s
    assert scale(0.2, v_h=0.0, v_r1=0.0, p=p0) == 1.0
    assert scale(0.1, v_h=0.0, v_r1=0.0, p=p0) == 0.0


def test_faster_approach_and_more_latency_lower_the_scale_and_motion_away_is_free():
    base = scale(0.8, v_r1=0.0)
    assert scale(0.8, v_r1=0.8) < base
    assert scale(0.8, v_r1=0.0, T_r=0.2) < base
    # a link moving away (negative closing speed) is treated like one at rest, not rewarded
    prox_away = proximity.compute([pole_link(-0.8)], [person(x_for_separation(0.8))])
    prox_still = proximity.compute([pole_link(0.0)], [person(x_for_separation(0.8))])
    tr = (person(x_for_separation(0.8)),)
    away = ssm.evaluate(P, prox_away, tr, 0.0)
    still = ssm.evaluate(P, prox_still, tr, 0.0)
    assert away.v_r1[0] == 0.0
    assert away.s[0] == pytest.approx(still.s[0])
    toward = ssm.evaluate(P, proximity.compute([pole_link(0.8)], [person(x_for_separation(0.8))]), tr, 0.0)
    assert toward.s[0] < still.s[0]


def test_separation_counts_z_d_once():
    x = x_for_separation(0.9)
    prox = proximity.compute([pole_link()], [person(x)])
    res = ssm.evaluate(P, prox, (person(x),), 0.0)
    assert prox.distance[0] == pytest.approx(0.9 - Z_D)         # FCL: to the capsule inflated by Z_d
    assert res.S[0] == pytest.approx(0.9)                       # S = d + Z_d
    assert res.K[0] == pytest.approx(1.6 * 0.1 + 0.1 + Z_D + 0.02)   # and Z_d is inside S_p


def test_human_speed_is_at_least_the_configured_speed_and_a_faster_approach_counts():
    x = x_for_separation(1.0)
    prox = proximity.compute([pole_link()], [person(x)])
    slow = ssm.evaluate(P, prox, (person(x, speed_toward_arm=0.5, v=(-0.5, 0)),), 0.0)
    fast = ssm.evaluate(P, prox, (person(x, speed_toward_arm=2.2, v=(-2.2, 0)),), 0.0)
    sideways = ssm.evaluate(P, prox, (person(x, speed_toward_arm=0.0, v=(-2.5, 0)),), 0.0)
    assert slow.v_h[0] == pytest.approx(1.6)
    assert fast.v_h[0] == pytest.approx(2.2)
    assert sideways.v_h[0] == pytest.approx(2.5)               # velocity toward the link's nearest point


def test_worst_case_uses_the_max_tcp_speed_and_latency_goes_into_the_reaction_time():
    x = x_for_separation(1.0)
    prox = proximity.compute([pole_link(0.1)], [person(x)])
    task, worst = ssm.evaluate_both(P, prox, (person(x),), 0.04, False, True)
    assert task.v_r1[0] == pytest.approx(0.1)
    assert worst.v_r1[0] == pytest.approx(P.max_tcp_speed_mps)
    assert task.T_r == pytest.approx(0.14)
    assert worst.s[0] < task.s[0]
