"""The scenario library: every scenario's expectations hold, each for its reason.

Each scenario runs at its own fidelity (pixels where perception matters).
A failure prints every expectation that did not hold with its value, and
the transitions, so that the cause is visible in the CI log.
"""

import glob

import pytest

from safetyd.scenario import load_scenario
from sim.replay import run_scenario

LIBRARY = sorted(glob.glob("scenarios/*.yaml"))


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: p.split("/")[-1][:-5])
def test_scenario_expectations_hold(path):
    ls = load_scenario(path)
    res = run_scenario(ls, keep_cycles=True)
    failed = [e for e in res.expectations if not e["passed"]]
    assert not failed, (f"{ls.scenario.name}: {failed}\ntransitions: "
                        f"{[(round(t['t'], 2), t['to'], t['reason']) for t in res.transitions]}")
    # the safety goal holds in every scenario, stated or not
    assert res.metrics["protective_violations"] == 0
