"""The paper's two-camera experiment (§V): path deviations, the height where the
paper's claim holds, the r-units and symmetric-task traps, and the CLI."""

import math

import numpy as np
import pytest

from safetyd.cli import main
from safetyd.servo.experiment import ExperimentConfig, run

FAST = dict(dt=0.02, duration=16.0)
MIRROR_TARGET = np.array([[0, 0, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0], [0, -0.15, 0], [0, 0, 0.05]], dtype=float)


@pytest.fixture(scope="module")
def low():
    return {f: run(ExperimentConfig(features=f, height=0.3, **FAST)) for f in ("uv", "rtheta")}


def test_both_feature_sets_reach_the_goal(low):
    for res in low.values():
        assert res.converged, (res.final_position_error, res.final_rotation_error)
        assert np.linalg.norm(res.e[-1]) < 1e-4 * np.linalg.norm(res.e[0])


def test_low_target_reproduces_the_papers_numbers(low):
    # paper: 0.42 m (u, v), 0.08 m (r, theta)
    assert 0.36 < low["uv"].max_deviation < 0.44
    assert 0.06 < low["rtheta"].max_deviation < 0.11


def test_uv_lifts_the_end_effector_rtheta_dips_toward_the_cameras(low):
    H = 0.3
    assert low["uv"].path[:, 2].max() > H + 0.3 and low["uv"].path[:, 2].min() >= H - 1e-6
    assert low["rtheta"].path[:, 2].max() <= H + 1e-6 and low["rtheta"].path[:, 2].min() < H - 0.05


def test_claim_reverses_for_a_high_target():
    uv = run(ExperimentConfig(features="uv", height=1.5, **FAST))
    rt = run(ExperimentConfig(features="rtheta", height=1.5, **FAST))
    assert rt.max_deviation > 2.0 * uv.max_deviation
    # (r, theta) keeps each point at constant incidence: the dip is about H (1 - 1/sqrt 2)
    assert rt.max_deviation == pytest.approx(1.5 * (1 - 1 / math.sqrt(2)), rel=0.1)


def test_pixel_r_weights_theta_out_and_the_task_fails():
    res = run(ExperimentConfig(features="rtheta", height=0.5, r_units="pixels", **FAST))
    assert res.final_position_error > 1.0
    # (u, v) does not depend on the units at all
    a = run(ExperimentConfig(features="uv", height=0.5, r_units="pixels", dt=0.05, duration=3.0))
    b = run(ExperimentConfig(features="uv", height=0.5, r_units="normalised", dt=0.05, duration=3.0))
    np.testing.assert_allclose(a.path, b.path, atol=1e-9)


def test_exactly_symmetric_task_stalls_on_the_half_turn():
    # a target mirror-symmetric about E's x = 0 plane, in a scene mirror-symmetric about x = 0:
    # no angular velocity about y or z can be chosen, so the 180 deg about Z never starts
    res = run(ExperimentConfig(features="uv", height=1.0, target_E=MIRROR_TARGET, dt=0.02, duration=4.0))
    assert np.abs(res.V[:, 4:]).max() < 1e-9
    assert res.final_rotation_error > math.radians(90)
    # breaking the symmetry by 1 cm on one point is enough
    broken = MIRROR_TARGET.copy()
    broken[3, 0] += 0.01
    assert run(ExperimentConfig(features="uv", height=1.0, target_E=broken, **FAST)).converged


def test_cli_prints_deviation_and_writes_figures(tmp_path, capsys):
    assert main(["servo", "--features", "rtheta", "--height", "0.3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "largest distance" in out and "0.09" in out
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["fig3_uv_image.png", "fig4_rtheta_image.png", "fig5_path.png", "fig6_uv_error.png",
                     "fig7_rtheta_error.png", "fig8_uv_screw.png", "fig9_rtheta_screw.png"]
    assert all((tmp_path / n).stat().st_size > 10_000 for n in names)


@pytest.mark.parametrize("argv", [["servo", "--features", "uv", "--height", "-1"],
                                  ["servo", "--features", "uv", "--height", "nan"],
                                  ["servo", "--features", "xy"]])
def test_cli_refuses_bad_input(argv, capsys, tmp_path):
    with pytest.raises(SystemExit) if "xy" in argv else _nullctx() as ctx:
        rc = main(argv + ["--out", str(tmp_path / "o")])
    code = ctx.value.code if "xy" in argv else rc
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("safetyd")


class _nullctx:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False
