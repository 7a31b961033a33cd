"""Scenario files: the library is valid, bad files are refused with their line."""

import glob
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from safetyd.errors import ConfigError
from safetyd.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = sorted(glob.glob(str(ROOT / "scenarios" / "*.yaml")))
LAB = str(ROOT / "zones" / "lab.yaml")

BASE = textwrap.dedent("""\
    version: 1
    name: t
    zones: {zones}
    duration_s: 5
    humans:
      - id: h1
        path:
          - {{t: 0.0, xy: [3.0, 0.0]}}
          - {{t: 2.0, xy: [1.0, 0.0]}}
    faults:
      - {{t: 1.0, camera: left, kind: dropout, duration_s: 1.0}}
    expect:
      - {{metric: false_stops, eq: 0}}
    """)


def test_library_has_at_least_15_valid_scenarios():
    assert len(LIBRARY) >= 15
    for f in LIBRARY:
        ls = load_scenario(f)
        assert ls.scenario.expect, f"{f} has no expectations"


def _issues(tmp_path, text):
    text = text.replace("{zones}", LAB)
    p = tmp_path / "s.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    return [str(i) for i in e.value.issues]


def test_valid_base(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(BASE.replace("{zones}", LAB).replace("{{", "{").replace("}}", "}"))
    assert load_scenario(p).scenario.humans[0].id == "h1"


@pytest.mark.parametrize("edit, where", [
    (("kind: dropout", "kind: meltdown"), ":11:"),
    (("camera: left", "camera: middle"), ":11:"),
    (("t: 2.0, xy", "t: 0.0, xy"), ":9:"),
    (("metric: false_stops", "metric: happiness"), ":13:"),
    (("duration_s: 5", "duration_s: five"), ":4:"),
    (("metric: false_stops, eq: 0", "reason_seen: nonsense"), ":13:"),
    (("metric: false_stops, eq: 0", "final_state: HAPPY"), ":13:"),
])
def test_bad_scenarios_are_refused_at_their_line(tmp_path, edit, where):
    text = BASE.replace("{{", "{").replace("}}", "}").replace(*edit)
    issues = _issues(tmp_path, text)
    assert issues and any(where in i for i in issues), issues


@pytest.mark.parametrize("edit, issue", [
    (("metric: false_stops", "metric: false_stop"), ":13:6: expect[0].metric: unknown metric 'false_stop'"),
    (("metric: false_stops, eq: 0", "state_at: 1.0, in: [SLOW, STPO]"), ":13:32: expect[0].in[1]: unknown state 'STPO'"),
    (("metric: false_stops, eq: 0", "state_at: 1.0"), ":13:5: expect[0].in: required key is missing"),
    (("metric: false_stops, eq: 0", "fals_stops: 0"), ":13:5: expect[0]: each expectation needs one of"),
    (("duration_s: 5", "duration_s: 5\narm: {task: swep}"), ":5:7: arm.task: Input should be 'sweep', 'idle' or"),
])
def test_one_mistake_is_one_line_naming_its_field(tmp_path, edit, issue):
    """An expectation (or a task) is validated as the kind its key names, so a typo is one line that
    names the field, not one line per kind it is not."""
    issues = _issues(tmp_path, BASE.replace("{{", "{").replace("}}", "}").replace(*edit))
    assert len(issues) == 1 and issue in issues[0], issues


@pytest.mark.parametrize("edit, issue", [
    (("t: 1.0, camera: left", "t: 6.0, camera: left"), ":11:6: faults[0].t: 6 s is after the run's end (duration_s 5)"),
    (("metric: false_stops, eq: 0", "state_at: 5.5, in: [RUN]"), ":13:6: expect[0].state_at: 5.5 s is after the run's end"),
    (("expect:", "commands:\n  - {t: 7, command: reset}\nexpect:"), ":13:6: commands[0].t: 7 s is after the run's end"),
])
def test_what_is_timed_after_the_run_ends_is_refused(tmp_path, edit, issue):
    """A fault, light change, command or state expectation after the end would never be applied or
    checked, and the run would pass without it."""
    issues = _issues(tmp_path, BASE.replace("{{", "{").replace("}}", "}").replace(*edit))
    assert len(issues) == 1 and issue in issues[0], issues


def test_check_command_validates_scenarios_and_zones_together():
    r = subprocess.run([sys.executable, "-m", "safetyd.cli", "check", *LIBRARY, LAB],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(": ok") == len(LIBRARY) + 1


@pytest.mark.parametrize("task, issue", [
    ("[{t: 3, joints_deg: [0,10,0,0,0,0,0]}, {t: 1, joints_deg: [0,20,0,0,0,0,0]}]",
     ":5:53: arm.task[1].t: waypoint times must increase (1 after 3)"),
    ("[{t: 1, joints_deg: [0,10,0,0,0,0,0]}, {t: 1, joints_deg: [0,20,0,0,0,0,0]}]",
     ":5:53: arm.task[1].t: waypoint times must increase (1 after 1)"),
])
def test_joint_waypoint_times_must_increase(tmp_path, task, issue):
    """Joint waypoints out of order or repeated: check passed them, then replay crashed (internal error
    ValueError from sim/arm.py)."""
    issues = _issues(tmp_path, BASE.replace("{{", "{").replace("}}", "}").replace(
        "duration_s: 5", "duration_s: 5\narm: {task: " + task + "}"))
    assert len(issues) == 1 and issues[0].endswith(issue), issues


# --- the scenario against its zone file, and keys that were silently ignored (review 2026-12-22)

def _located(tmp_path, text, zones=LAB):
    p = tmp_path / "s.yaml"
    p.write_text(text.replace("{zones}", zones).replace("{{", "{").replace("}}", "}"))
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    return [str(i) for i in e.value.issues], p


def test_a_scenario_room_larger_than_the_zone_files_room_is_refused(tmp_path):
    """Zone room [3.2, 3.2, 3]: the tracker dropped the person ~2.5 m out, RUN ("clear") at full speed."""
    z = tmp_path / "small.yaml"
    z.write_text(Path(LAB).read_text() + "room_size_m: [3.2, 3.2, 3]\n")
    issues, p = _located(tmp_path, BASE, str(z))
    assert issues == [f"{p}:3:1: zones: room.size_m [10, 10, 3] (the default) is larger in x or y than the zone "
                      f"file's room_size_m [3.2, 3.2, 3.0] ({z}): people in the difference would be dropped by the "
                      "tracker, unseen"], issues
    issues, p = _located(tmp_path, BASE.replace("duration_s: 5", "duration_s: 5\nroom: {size_m: [12, 10, 3]}"))
    assert len(issues) == 1 and issues[0].startswith(f"{p}:5:8: room.size_m: room.size_m [12.0, 10.0, 3.0] is "
                                                     "larger in x or y than the zone file's room_size_m [10, 10, 3]"), issues
    low = tmp_path / "low.yaml"                          # a lower ceiling drops nobody: the tracker works on the floor
    low.write_text(Path(LAB).read_text() + "room_size_m: [10, 10, 2.8]\n")
    ok = tmp_path / "ok.yaml"
    ok.write_text(BASE.replace("{zones}", str(low)).replace("{{", "{").replace("}}", "}"))
    assert load_scenario(ok).zones.room_size_m == [10.0, 10.0, 2.8]


def test_a_person_who_never_enters_the_room_is_refused(tmp_path):
    text = BASE.replace("duration_s: 5", "duration_s: 5\nroom: {size_m: [1, 1, 3]}")
    issues, p = _located(tmp_path, text)
    assert f"{p}:8:5: humans[0].path: person 'h1' never enters the room (1 x 1 m): nothing would be measured" in issues


def test_a_person_starting_inside_the_arm_is_refused(tmp_path):
    issues, p = _located(tmp_path, BASE.replace("xy: [3.0, 0.0]", "xy: [0.0, 0.0]"))
    assert issues == [f"{p}:8:18: humans[0].path[0].xy: person 'h1' starts inside the arm (link s1 at 0.00 m, less "
                      "than its radius plus the person's)"], issues


@pytest.mark.parametrize("expect, issue", [
    ("{metric: false_stops, ge: 5, le: 1}", ":13:5: expect[0]: false_stops >= 5 and false_stops <= 1 can never hold "
     "(false_stops is at least 0)"),
    ("{metric: false_stops, lt: 0}", ":13:5: expect[0]: false_stops < 0 can never hold (false_stops is at least 0)"),
    ("{metric: full_speed_fraction, gt: 1}", ":13:5: expect[0]: full_speed_fraction > 1 can never hold "
     "(full_speed_fraction is between 0 and 1)"),
    ("{metric: min_separation_m, gt: 1, lt: 1}", ":13:5: expect[0]: min_separation_m > 1 and min_separation_m < 1 "
     "can never hold (min_separation_m is at least 0)"),
])
def test_an_expectation_that_can_never_hold_is_refused(tmp_path, expect, issue):
    issues, p = _located(tmp_path, BASE.replace("{{metric: false_stops, eq: 0}}", expect))
    assert issues == [f"{p}{issue}"], issues


@pytest.mark.parametrize("expect", ["{metric: false_stops, ge: 1, le: 1}", "{metric: full_speed_fraction, ge: 1}",
                                    "{metric: min_separation_m, gt: 0.5, lt: 0.6}", "{metric: track_recall, eq: 1}",
                                    "{metric: min_separation_m, gt: 1.0}", "{metric: cycle_p99_ms, gt: 0}",
                                    "{metric: min_separation_while_moving_m, gt: 0.5}"])
def test_expectations_that_can_hold_still_pass(tmp_path, expect):
    p = tmp_path / "s.yaml"
    p.write_text(BASE.replace("{zones}", LAB).replace("{{", "{").replace("}}", "}").replace(
        "{metric: false_stops, eq: 0}", expect))
    assert load_scenario(p).scenario.expect


def test_a_fault_at_the_runs_end_is_refused(tmp_path):
    issues, p = _located(tmp_path, BASE.replace("t: 1.0, camera: left", "t: 5, camera: left"))
    assert issues == [f"{p}:11:6: faults[0].t: 5 s is at the run's end (duration_s 5): it would never take effect"]


@pytest.mark.parametrize("fault, issue", [
    ("{t: 2, camera: left, kind: dropout, joint: 3}", ":11:41: faults[0].joint: dropout takes no joint (only "
     "encoder_bias does)"),
    ("{t: 2, camera: left, kind: freeze, value_deg: 5}", ":11:40: faults[0].value_deg: freeze takes no value_deg "
     "(only encoder_bias does)"),
])
def test_keys_of_another_fault_kind_are_refused(tmp_path, fault, issue):
    """joint and value_deg on a camera fault were accepted and ignored."""
    issues, p = _located(tmp_path, BASE.replace("{{t: 1.0, camera: left, kind: dropout, duration_s: 1.0}}", fault))
    assert issues == [f"{p}{issue}"], issues


def test_a_missing_zone_file_is_reported_at_the_scenarios_zones_line(tmp_path):
    """It was `s/../zones/nothere.yaml:1:1: (file): cannot read`, naming neither the scenario nor its line."""
    p = tmp_path / "s.yaml"
    p.write_text("version: 1\nname: a\nzones: ../zones/nothere.yaml\nduration_s: 5\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert [str(i) for i in e.value.issues] == [
        f"{p}:3:1: zones: cannot read zone file '{tmp_path / '../zones/nothere.yaml'}': no such file"]
