"""Physically honest synthetic recordings (``dodgelab synth``).

Public API: :func:`~dodgelab.synth.suites.load_suite`,
:func:`~dodgelab.synth.suites.expand_suite`, :func:`~dodgelab.synth.suites.synth_suite`,
:func:`~dodgelab.synth.suites.synth_scenario`, :func:`~dodgelab.synth.record.synth_trial`
and :func:`~dodgelab.synth.world.miss_distance` (no-dodge score without rendering).
"""

from dodgelab.synth.record import synth_trial
from dodgelab.synth.scenario import Scenario
from dodgelab.synth.suites import expand_suite, load_suite, synth_scenario, synth_suite
from dodgelab.synth.world import miss_distance, plan_trial

__all__ = ["Scenario", "expand_suite", "load_suite", "miss_distance", "plan_trial",
           "synth_scenario", "synth_suite", "synth_trial"]
