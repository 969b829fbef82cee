"""The multi-segment built-ins through the whole loop (EKF on every tracker, the safe planner)."""

import pytest

from continuum import metrics, scenarios
from continuum.simulation import Simulation

MULTI_SEGMENT = [name for name in scenarios.builtin_names() if scenarios.load_scenario(name).robot.n_segments > 1]


def test_the_multi_segment_builtins_are_listed():
    assert set(MULTI_SEGMENT) == {"two-segment-mid-x", "two-segment-junction-y", "three-segment-mid-x"}


@pytest.mark.slow
@pytest.mark.parametrize("name", MULTI_SEGMENT)
def test_safe_clears_every_multi_segment_builtin_and_holds_the_tip(name):
    sc = scenarios.load_scenario(name)
    sim = Simulation(sc)
    summary = metrics.summarize(sim.run(), sim.scenario, 1.0)
    assert summary["collisions"] == 0 and summary["min_clearance_m"] > 0.0
    assert summary["observability_rank"] == 3 * sc.robot.n_segments
    # the tip comes back to its target once the obstacle has passed
    assert summary["tip_error_final_m"] < 1e-3
    # the redundancy keeps the tip nearer its target than the single segment of Fig. 8a does
    single = Simulation(scenarios.load_scenario("obstacle-mid-x"))
    reference = metrics.summarize(single.run(), single.scenario, 1.0)
    assert summary["max_tip_deviation_m"] < reference["max_tip_deviation_m"]
