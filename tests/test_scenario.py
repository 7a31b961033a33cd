"""Scenario files: the library is valid, bad files are refused with their line."""

import glob
import subprocess
import sys
import textwrap

import pytest

from safetyd.errors import ConfigError
from safetyd.scenario import load_scenario

LIBRARY = sorted(glob.glob("scenarios/*.yaml"))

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


def _write(tmp_path, text):
    p = tmp_path / "s.yaml"
    p.write_text(text.format(zones="/work/main/zones/lab.yaml") if "{zones}" in text else text)
    return p


def test_library_has_at_least_15_valid_scenarios():
    assert len(LIBRARY) >= 15
    for f in LIBRARY:
        ls = load_scenario(f)
        assert ls.scenario.expect, f"{f} has no expectations"


def _issues(tmp_path, text):
    import os
    text = text.replace("{zones}", os.path.abspath("zones/lab.yaml"))
    p = tmp_path / "s.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    return [str(i) for i in e.value.issues]


def test_valid_base(tmp_path):
    import os
    p = tmp_path / "s.yaml"
    p.write_text(BASE.replace("{zones}", os.path.abspath("zones/lab.yaml")).replace("{{", "{").replace("}}", "}"))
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


def test_check_command_validates_scenarios_and_zones_together():
    r = subprocess.run([sys.executable, "-m", "safetyd.cli", "check", *LIBRARY, "zones/lab.yaml"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(": ok") == len(LIBRARY) + 1
