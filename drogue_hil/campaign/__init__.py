"""Campaigns: many runs (seeds x grid x control arm) on Dask, committed per run, resumable.

:mod:`.spec` reads and checks the campaign file and expands it into runs; :mod:`.worker` executes
one run in a worker process; :mod:`.engine` submits the runs, commits each result as it arrives
(:mod:`.store`), and summarizes (:mod:`.stats`, :mod:`.capture`, :mod:`.plots`).
"""

from .engine import run_campaign
from .spec import CampaignSpec, Plan, parse_spec, plan
from .store import SpecMismatch

__all__ = ["CampaignSpec", "Plan", "SpecMismatch", "parse_spec", "plan", "run_campaign"]
