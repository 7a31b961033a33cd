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


# --- bounds (docs/zones.md "Bounds"): a review (2026-12-22) found values check accepted that then hung,
# overflowed, latched FAULT, or made people invisible at run time


def test_min_blob_area_is_bounded_by_a_small_person_at_the_far_corner(tmp_path):
    """SAFETY: min_blob_area_px 1e9 made every person invisible (track_recall 0, full speed at 0.9 m).
    The bound: the blob of a 0.9 m person at the room's farthest corner (82 px for the lab)."""
    from safetyd.config import BLOB_AREA_MARGIN, person_blob_area_px
    from safetyd.camera.fisheye import FisheyeCamera
    import math
    issues = _issues(tmp_path, GOOD + "perception:\n  min_blob_area_px: 1000000000\n")
    assert issues == [f"{tmp_path / 'z.yaml'}:8:3: perception.min_blob_area_px: 1e+09 is above 148 px, the blob "
                      "of a 0.9 m tall person at the room's farthest corner (or 7.5 m away): such a person "
                      "would never be detected"], issues
    assert load_zones(_write(tmp_path, GOOD + "perception:\n  min_blob_area_px: 148\n")).perception.min_blob_area_px == 148
    assert len(_issues(tmp_path, GOOD + "perception:\n  min_blob_area_px: 149\n")) == 1
    cfg = load_zones("zones/lab.yaml")
    cam = FisheyeCamera.from_config(cfg.cameras[0])           # left, x = -0.35: its far corner is (5, +-5)
    far = person_blob_area_px(cam, math.radians(92.5), (5, 5))
    near = person_blob_area_px(cam, math.radians(92.5), (-5, 5))
    assert 140 < far < near and BLOB_AREA_MARGIN * far > cfg.perception.min_blob_area_px


@pytest.mark.parametrize("section, key, value, message", [
    ("ssm", "human_speed_mps", "1e308", "Input should be less than or equal to 12.5"),
    ("robot", "reaction_time_s", "1e300", "Input should be less than or equal to 2"),
    ("restart", "hysteresis_m", "1000", "Input should be less than or equal to 1"),
    ("tracking", "gate_mahalanobis", "1e308", "Input should be less than or equal to 10"),
    ("coverage", "watch_radius_m", "1e6", "Input should be less than or equal to 20"),
    ("service", "cycle_hz", "1e6", "Input should be less than or equal to 1000"),
    ("perception", "frame_rate_hz", "1e5", "Input should be less than or equal to 120"),
    ("health", "max_cycle_s", "1e-6", "Input should be greater than or equal to 0.02"),
    ("perception", "k_sigma", "1e6", "1e+06 x perception.sigma_floor 4 is above 127.5 (half the 8-bit range): no "
     "person would differ from the background by that much"),
])
def test_upper_bounds_are_refused_at_the_key(tmp_path, section, key, value, message):
    issues = _issues(tmp_path, GOOD + f"{section}:\n  {key}: {value}\n")
    assert issues == [f"{tmp_path / 'z.yaml'}:8:3: {section}.{key}: {message}"], issues


def test_huge_integer_is_a_located_refusal_not_an_overflow(tmp_path):
    issues = _issues(tmp_path, GOOD + "ssm:\n  human_speed_mps: 1" + "0" * 400 + "\n")
    assert issues == [f"{tmp_path / 'z.yaml'}:8:3: ssm.human_speed_mps: expected a finite number, got an integer of "
                      "401 digits"], issues


def test_radius_px_larger_than_the_image_diagonal_is_refused(tmp_path):
    issues = _issues(tmp_path, GOOD.replace("position_m: [-0.35, 0.0, 0.45]",
                                            "position_m: [-0.35, 0.0, 0.45]\n    radius_px: 1e9"))
    assert issues == [f"{tmp_path / 'z.yaml'}:5:5: cameras[0].radius_px: 1e+09 is larger than the 640x480 "
                      "image's diagonal (800 px): the image would be a sliver of the lens"], issues


def test_inverted_region_of_interest_is_refused(tmp_path):
    issues = _issues(tmp_path, GOOD + "perception:\n  roi_min_incidence_deg: 90\n  roi_max_incidence_deg: 10\n")
    assert issues == [f"{tmp_path / 'z.yaml'}:8:3: perception.roi_min_incidence_deg: 90 must be below "
                      "perception.roi_max_incidence_deg (10): the region of interest would be empty"], issues


def test_room_size_is_bounded(tmp_path):
    issues = _issues(tmp_path, GOOD + "room_size_m: [1e6, 10, 3]\n")
    assert issues == [f"{tmp_path / 'z.yaml'}:7:15: room_size_m[0]: Input should be less than or equal to 100"], issues


# --- contradictions between keys: each valid alone, together the arm never works


@pytest.mark.parametrize("extra, where, message", [
    ("health:\n  frame_timeout_s: 0.01\n", "8:3: health.frame_timeout_s: 0.01 s",
     "1/perception.frame_rate_hz = 0.0667 s"),
    ("health:\n  freeze_s: 0.01\n", "8:3: health.freeze_s: 0.01 s", "1/perception.frame_rate_hz = 0.0667 s"),
    ("perception:\n  frame_rate_hz: 0.01\n", "8:3: perception.frame_rate_hz: health.frame_timeout_s 0.2 s",
     "1/perception.frame_rate_hz = 100 s"),
])
def test_frame_timeouts_shorter_than_a_frame_period_are_refused(tmp_path, extra, where, message):
    """health.frame_timeout_s or freeze_s 0.01 (shorter than the 1/15 s frame period), or a tiny frame
    rate: accepted, then STARTUP for the whole run with no reason."""
    issues = _issues(tmp_path, GOOD + extra)
    assert len(issues) == 1 and issues[0].startswith(f"{tmp_path / 'z.yaml'}:{where} is shorter than one frame "
                                                     "period"), issues
    assert message in issues[0] and "would look stale or frozen between its frames" in issues[0]


def test_frame_timeouts_of_one_frame_period_and_slow_cycles_are_accepted(tmp_path):
    """Review: 10 Hz frames and 10 Hz cycles with the default frame_timeout_s 0.2 (and 0.15) were refused
    (the rule asked for more than a frame period plus a cycle); replayed with the check bypassed they ran
    with no stale or frozen camera (largest frame age 0.100 s)."""
    for extra in ("perception:\n  frame_rate_hz: 10\nservice:\n  cycle_hz: 10\n",
                  "perception:\n  frame_rate_hz: 10\nservice:\n  cycle_hz: 10\nhealth:\n  frame_timeout_s: 0.15\n"
                  "  freeze_s: 0.15\n",
                  "health:\n  frame_timeout_s: 0.0667\n"):
        assert load_zones(_write(tmp_path, GOOD + extra)).health.frame_timeout_s >= 0.0667, extra
    slow = _issues(tmp_path, GOOD + "service:\n  cycle_hz: 0.01\n")        # a tiny cycle rate: the dead-man's rule
    assert len(slow) == 1 and ":8:3: service.cycle_hz: service.dead_man_s" in slow[0], slow


def test_dead_man_shorter_than_two_cycles_is_refused(tmp_path):
    issues = _issues(tmp_path, GOOD + "service:\n  dead_man_s: 0.0001\n")
    assert issues == [f"{tmp_path / 'z.yaml'}:8:3: service.dead_man_s: 0.0001 s is shorter than two cycles "
                      "(1/service.cycle_hz = 0.0333 s): the arm would be stopped between any two commands"], issues


def test_a_camera_that_sees_nobody_in_the_room_is_refused(tmp_path):
    issues = _issues(tmp_path, GOOD.replace("position_m: [-0.35, 0.0, 0.45]",
                                            "position_m: [-0.35, 0.0, 0.45]\n    fov_deg: 1"))
    assert issues == [f"{tmp_path / 'z.yaml'}:3:5: cameras[0].rpy_deg: with rpy_deg [0, 0, 0] and fov_deg 1 "
                      "this camera sees nobody standing anywhere on the room's floor (10 x 10 m)"], issues


def test_check_fails_for_a_camera_that_sees_none_of_the_watched_floor(tmp_path):
    """Both cameras looking down (rpy [180, 0, 0]): check exited 0 even with --coverage, which itself reported
    the floor unseen; replay was STOP unseen_space the whole run."""
    z = _write(tmp_path, GOOD.replace("position_m: [-0.35, 0.0, 0.45]",
                                      "position_m: [-0.35, 0.0, 0.45]\n    rpy_deg: [180, 0, 0]"))
    r = subprocess.run([sys.executable, "-m", "safetyd.cli", "check", str(z)], capture_output=True, text=True)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.strip() == (f"{z}:5:5: cameras[0].rpy_deg: camera 'left' sees none of the floor within "
                                "coverage.watch_radius_m (3.5 m) of the base axis (rpy_deg [180.0, 0.0, 0.0], fov_deg "
                                "185): a standing person there is never in its clear view")



def test_check_only_warns_for_one_camera_blind_to_the_watched_floor_among_others(tmp_path):
    """Review: a third camera watching a corner (down-looking, 90 deg) made check exit 2, with coverage on or
    off, while replay with the same file passed with the lab's figures: refused only when every camera is
    blind to the floor near the arm, else a warning."""
    third = ("  - name: corner\n    position_m: [-4.5, 4.5, 2.8]\n    rpy_deg: [180, 0, 0]\n    fov_deg: 90\n")
    lab = Path("zones/lab.yaml").read_text()
    assert "\nssm:" in lab
    for extra in ("", "coverage:\n  enabled: false\n"):
        z = _write(tmp_path, lab.replace("\nssm:", "\n" + third + "ssm:", 1) + extra)
        r = subprocess.run([sys.executable, "-m", "safetyd.cli", "check", str(z)], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr
        assert r.stdout.strip() == f"{z}: ok"
        assert r.stderr.startswith(f"warning: {z}:") and "camera 'corner' sees none of the floor" in r.stderr, r.stderr


# --- the YAML loader


def test_merge_keys_are_refused_at_the_merge(tmp_path):
    """`- <<: *cam` crashed check/replay (internal error KeyError: ruamel keeps no location for merged keys)."""
    text = GOOD.replace("zones:", "  - <<: *cam\n    name: right\nzones:").replace("  - name: left", "  - &cam\n    name: left")
    issues = _issues(tmp_path, text)
    assert issues == [f"{tmp_path / 'z.yaml'}:6:5: cameras[1].<<: merge keys (<<) are not supported: write the keys "
                      "out (anchors and aliases are fine)"], issues
    text = text.replace("  - <<: *cam\n    name: right\n", "  - *cam\n")      # a plain alias is fine (here: a duplicate, located at the anchor's key)
    assert _issues(tmp_path, text) == [f"{tmp_path / 'z.yaml'}:4:5: cameras[1].name: camera name 'left' is used twice"]


def test_an_alias_bomb_is_refused_fast_at_its_key(tmp_path):
    """9 levels of 9 aliases (billion laughs): check ran 47 s, then MemoryError (exit 1)."""
    import time
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]
    t0 = time.perf_counter()
    issues = _issues(tmp_path, GOOD + "\n".join(lines) + "\n")
    assert time.perf_counter() - t0 < 5
    assert issues == [f"{tmp_path / 'z.yaml'}:12:1: a5: more than 100000 values once aliases are expanded "
                      "(an alias bomb?)"], issues


def test_speed_scale_on_a_protective_zone_is_refused(tmp_path):
    """It was accepted and ignored (a protective zone stops the arm)."""
    issues = _issues(tmp_path, GOOD.replace("radius_m: 0.5}", "radius_m: 0.5, speed_scale: 0.3}"))
    assert issues == [f"{tmp_path / 'z.yaml'}:6:86: zones[0].speed_scale: a protective zone stops the arm; "
                      "speed_scale is for warning zones"], issues


@pytest.mark.parametrize("broken, why", [
    (('<visual><origin xyz="0 0 0.1585"/><geometry><capsule radius="0.085"',
      '<visual><origin xyz="0 0 0.1585"/><geometry><capsule'), "link s1: visual capsule needs finite positive radius and length"),
    (('<visual><origin xyz="0 0 0.20"/>', '<visual><origin xyz="nan 0 0.20"/>'),
     "link base: visual origin needs three finite numbers each for xyz and rpy"),
])
def test_a_urdf_visual_shape_the_renderer_cannot_load_is_refused_at_robot_model(tmp_path, broken, why):
    """A visual capsule without a radius passed check; the pixels replay then failed with an internal
    error (pybullet: Cannot load URDF file)."""
    from importlib import resources
    pa10 = (resources.files("safetyd") / "models" / "pa10.urdf").read_text()
    assert broken[0] in pa10
    urdf = tmp_path / "v.urdf"
    urdf.write_text(pa10.replace(broken[0], broken[1], 1))
    issues = _issues(tmp_path, "robot:\n  model: " + str(urdf) + "\n" + GOOD)
    assert issues == [f"{tmp_path / 'z.yaml'}:2:3: robot.model: cannot use arm model '{urdf}': {urdf}: {why}"], issues


@pytest.mark.parametrize("text, issue", [
    ("- 1\n- 2\n", "1:1: (document): expected a mapping of keys (key: value lines), got a list"),
    ("42\n", "1:1: (document): expected a mapping of keys (key: value lines), got 42"),
    (GOOD + "1: 2\n", "7:1: (key): a key must be a name (such as human_speed_mps), not 1"),
    (GOOD + "~: 2\n", "7:1: (key): a key must be a name (such as human_speed_mps), not null"),
])
def test_a_document_that_is_not_a_mapping_and_keys_that_are_not_names_are_worded_for_people(tmp_path, text, issue):
    """They were reported as "Input should be a valid dictionary or instance of ZoneConfig" and
    "[1]: Keys should be strings" (the key shown as a list index)."""
    assert _issues(tmp_path, text) == [f"{tmp_path / 'z.yaml'}:{issue}"]
