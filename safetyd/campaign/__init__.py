"""Randomized scenario campaigns: safety evidence in numbers (issue 9).

One idea per module:

- ``generate``: N random scenarios from one seed, each written as a real
  scenario file (SPEC section 5) that ``safetyd replay`` reruns exactly;
- ``run``: runs them in parallel (one simulator per worker process) and
  turns each result into a small, picklable ``RunRecord`` with a diagnosis
  of every protective violation and false stop;
- ``summary``: pools the records into ``summary.json`` (summed or
  worst-cased metrics, the goals) and saves the failing and worst cases;
- ``report``: the one-page Markdown report with its figures.

``safetyd`` never imports ``sim``: workers find the simulator through
``safetyd.simulator.load()``.
"""

from safetyd.campaign.generate import GeneratorConfig, generate_scenario, run_seed, scenario_yaml
from safetyd.campaign.run import RunRecord, run_campaign, run_one
from safetyd.campaign.summary import GOALS, summarise

__all__ = ["GeneratorConfig", "generate_scenario", "run_seed", "scenario_yaml", "RunRecord", "run_campaign",
           "run_one", "GOALS", "summarise"]
