"""Zone files: strict validation with file:line:col errors, duplicate keys refused."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from safetyd.config import load_zones
from safetyd.errors import ConfigError

GOOD = textwrap.dedent("""\
    version: 1
    cameras:
      - name: left
        position_m: [-0.35, 0.0, 0.45]
    zones:
      - {name: cell, kind: protective, shape: cylinder, center_m: [0, 0], radius_m: 0.5}
    """)


def _write(tmp_path, text, name="z.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _issues(tmp_path, text):
    with pytest.raises(ConfigError) as e:
        load_zones(_write(tmp_path, text))
    return [str(i) for i in e.value.issues]


@pytest.mark.parametrize("f", sorted(str(p) for p in Path("zones").glob("*.yaml")))
def test_example_zone_files_are_valid(f):
    cfg = load_zones(f)
    assert cfg.cameras and all(c.fov_deg == 185 for c in cfg.cameras)


def test_lab_is_the_papers_two_camera_setup():
    cfg = load_zones("zones/lab.yaml")
    assert [c.name for c in cfg.cameras] == ["left", "right"]
    assert [c.image_size for c in cfg.cameras] == [[640, 480], [640, 480]]
    xs = sorted(c.position_m[0] for c in cfg.cameras)
    assert xs[0] < 0 < xs[1]            # one on each side of the arm


def test_duplicate_key_is_an_error_with_its_line(tmp_path):
    text = GOOD.replace("radius_m: 0.5}", "radius_m: 0.5, radius_m: 5.0}")
    issues = _issues(tmp_path, text)
    assert len(issues) == 1 and ":6:" in issues[0] and "zones[0].radius_m: duplicate key" in issues[0]
    issues = _issues(tmp_path, GOOD + "ssm:\n  human_speed_mps: 1.6\n  human_speed_mps: 2.0\n")
    assert issues == [f"{tmp_path / 'z.yaml'}:9:3: ssm.human_speed_mps: duplicate key (each key may appear once)"]


def test_unknown_key_wrong_type_and_negative_radius_are_located(tmp_path):
    text = GOOD + "ssm:\n  human_speed_mps: yes\n  bogus: 1\n"
    text = text.replace("radius_m: 0.5", "radius_m: -0.5")
    issues = _issues(tmp_path, text)
    assert any(":8:3: ssm.human_speed_mps: expected a number, got 'yes'" in i for i in issues)
    assert any(":9:3: ssm.bogus: unknown key" in i for i in issues)
    assert any("zones[0].radius_m" in i and ":6:" in i for i in issues)


@pytest.mark.parametrize("fov, ok", [(185, True), (360, True), (361, False), (0, False), (-10, False)])
def test_fov_must_be_in_0_360(tmp_path, fov, ok):
    text = GOOD.replace("position_m: [-0.35, 0.0, 0.45]", f"position_m: [-0.35, 0.0, 0.45]\n    fov_deg: {fov}")
    if ok:
        assert load_zones(_write(tmp_path, text)).cameras[0].fov_deg == fov
    else:
        assert any("cameras[0].fov_deg" in i for i in _issues(tmp_path, text))


def test_camera_names_must_be_unique(tmp_path):
    text = GOOD.replace("zones:", "  - name: left\n    position_m: [0.35, 0.0, 0.45]\nzones:")
    issues = _issues(tmp_path, text)
    assert any(":5:5: cameras[1].name: camera name 'left' is used twice" in i for i in issues), issues


def test_camera_outside_the_room_is_refused_at_its_position(tmp_path):
    issues = _issues(tmp_path, GOOD.replace("[-0.35, 0.0, 0.45]", "[-7.0, 0.0, 0.45]"))
    assert len(issues) == 1 and ":4:5: cameras[0].position_m: [-7.0, 0.0, 0.45] is outside the room" in issues[0], issues


def test_more_required_cameras_than_cameras_is_refused_at_the_key(tmp_path):
    issues = _issues(tmp_path, GOOD + "health:\n  min_cameras: 2\n")
    assert issues == [f"{tmp_path / 'z.yaml'}:8:3: health.min_cameras: 2 but only 1 cameras are configured"], issues


@pytest.mark.parametrize("value,ok", [(0.0, True), (1.1, True), (0.5, True), (0.3, False), (1.75, False), (2.0, False)])
def test_short_height_is_off_or_a_height_under_the_standing_prior(tmp_path, value, ok):
    text = GOOD + f"tracking:\n  short_height_m: {value}\n"
    if ok:
        assert load_zones(_write(tmp_path, text)).tracking.short_height_m == value
    else:
        issues = _issues(tmp_path, text)
        assert len(issues) == 1 and "tracking.short_height_m" in issues[0] and ":8:3:" in issues[0], issues


def test_check_command_exit_codes_and_one_line_per_error(tmp_path):
    good = _write(tmp_path, GOOD, "good.yaml")
    bad = _write(tmp_path, GOOD.replace("version: 1", "version: 1\nversion: 2"), "bad.yaml")
    r = subprocess.run([sys.executable, "-m", "safetyd.cli", "check", str(good)], capture_output=True, text=True)
    assert r.returncode == 0
    r = subprocess.run([sys.executable, "-m", "safetyd.cli", "check", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().startswith(f"{bad}:2:1: version: duplicate key")


def test_an_arm_model_the_daemon_cannot_model_is_refused_at_robot_model(tmp_path):
    """A box on a moving link (a gripper, say) used to be dropped without a word: no capsule, so the
    distance checks and the ground truth never saw it.  The zone file is now refused at robot.model,
    as is a URDF that is not there; the base's own box (it does not move) is fine."""
    from importlib import resources
    pa10 = (resources.files("safetyd") / "models" / "pa10.urdf").read_text()
    assert "<box" in pa10                                     # the mobile base: accepted
    boxed = tmp_path / "gripper.urdf"
    boxed.write_text(pa10.replace('<link name="tool">', '<link name="tool">\n    <collision><geometry>'
                                  '<box size="0.1 0.2 0.12"/></geometry></collision>'))
    issues = _issues(tmp_path, "robot:\n  model: " + str(boxed) + "\n" + GOOD)
    assert len(issues) == 1 and ":2:3: robot.model: cannot use arm model" in issues[0], issues
    assert "link tool: collision geometry box is not supported on a moving link" in issues[0]
    missing = _issues(tmp_path, "robot:\n  model: " + str(tmp_path / "nowhere.urdf") + "\n" + GOOD)
    assert len(missing) == 1 and "No such file" in missing[0], missing


@pytest.mark.parametrize("broken, why", [
    (('<sphere radius="0.03"/></geometry></collision>', '<sphere/></geometry></collision>'), "malformed URDF"),
    (('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>'), "is not a direction"),
    (('<sphere radius="0.03"/></geometry></collision>', '<sphere radius="-0.03"/></geometry></collision>'),
     "finite positive radius"),
    (('<sphere radius="0.03"/></geometry></collision>', '<sphere radius="nan"/></geometry></collision>'),
     "finite positive radius"),
])
def test_a_urdf_with_a_missing_or_meaningless_number_is_refused_at_robot_model(tmp_path, broken, why):
    """A review found URDFs that `safetyd check` passed (a zero axis, a negative or NaN radius: the
    daemon then latched an invalid_input FAULT every cycle) or crashed on (a sphere without a radius:
    internal error, exit 1).  Each is now refused at robot.model."""
    from importlib import resources
    pa10 = (resources.files("safetyd") / "models" / "pa10.urdf").read_text()
    old, new = broken
    assert old in pa10
    bad = tmp_path / "bad.urdf"
    bad.write_text(pa10.replace(old, new, 1))
    issues = _issues(tmp_path, "robot:\n  model: " + str(bad) + "\n" + GOOD)
    assert len(issues) == 1 and ":2:3: robot.model: cannot use arm model" in issues[0] and why in issues[0], issues



@pytest.mark.parametrize("edit, why", [
    (lambda u: u.replace('"tool"', '"flange"'), "no link 'tool'"),
    (lambda u: __import__("re").sub(r'"mark(\d)', r'"marker\1', u), "mark0, mark1, mark2, mark3, mark4 are missing"),
    (lambda u: u.replace('<parent link="tool"/><child link="mark3"/>', '<parent link="s1"/><child link="mark3"/>'),
     "mark3 are not rigidly attached"),
])
def test_a_urdf_without_the_mark_the_pose_check_needs_is_refused_at_robot_model(tmp_path, edit, why):
    """A review found URDFs `safetyd check` passed but the daemon could never run: no `tool` link (the
    first pose check raised KeyError: FAULT internal_error), or the mark's points under other names
    (no estimate ever: STOP pose_unverified for good).  Now refused at robot.model, naming what is missing."""
    from importlib import resources
    pa10 = (resources.files("safetyd") / "models" / "pa10.urdf").read_text()
    bad = tmp_path / "bad.urdf"
    bad.write_text(edit(pa10))
    assert bad.read_text() != pa10
    issues = _issues(tmp_path, "robot:\n  model: " + str(bad) + "\n" + GOOD)
    assert len(issues) == 1 and ":2:3: robot.model: cannot use arm model" in issues[0] and why in issues[0], issues
