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
