"""Finding the simulator without importing it.

``safetyd`` never imports ``sim``: the commands that need a simulated cell
(replay, demo, campaign, run --sim) look it up through the
``safetyd.simulators`` entry-point group declared in pyproject.toml, so a
different simulator (or none, on a robot) can be installed instead.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

DEFAULT = "pybullet"


class NoSimulator(RuntimeError):
    pass


def load(name: str = DEFAULT):
    """The simulator module registered under ``name``; it provides
    ``run_scenario(loaded, ...)`` (see sim/replay.py)."""
    for ep in entry_points(group="safetyd.simulators"):
        if ep.name == name:
            return ep.load()
    try:  # an editable checkout that was not reinstalled since the entry point was added
        return importlib.import_module("sim.replay")
    except ImportError:
        raise NoSimulator(f"no simulator {name!r} is installed (entry point group safetyd.simulators)") from None
