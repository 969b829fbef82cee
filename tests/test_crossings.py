"""continuum.crossings: the static-clearance search for any number of segments
and the limits of random_crossings."""

import dataclasses

import numpy as np
import pytest

from continuum import crossings
from continuum.params import ObstacleSpec, RobotParams, SegmentParams

ONE = RobotParams()
#: Two segments, each half of ONE: the poses q1 = q2 = q/2 are ONE's poses.
HALVES = RobotParams(
    radius=ONE.radius,
    segments=(SegmentParams(d=ONE.d, q0=(0.05, 0.05, 0.05), q_min=0.04, q_max=0.06),) * 2,
)


def crossing(robot, xi=0.6, offset=0.008, heading=0.7):
    return crossings.crossing_scenario(crossings.Crossing(xi, heading, offset, 1, 0.008), robot=robot)


@pytest.mark.parametrize("robot", [ONE, HALVES], ids=["one segment", "two segments"])
def test_a_path_through_the_base_leaves_exactly_minus_the_radii(robot):
    """The base point is the origin in every pose, so no pose keeps more than
    -(body radius + obstacle radius) from a line through it, and every pose
    keeps exactly that (the origin is the body's closest point to the line)."""
    sc = crossing(robot)
    obs = ObstacleSpec(radius=0.005, position=(-0.1, 0.0, 0.0), velocity=(0.01, 0.0, 0.0))
    sc = dataclasses.replace(sc, obstacles=(obs,))
    assert crossings.best_static_clearance(sc) == pytest.approx(-(robot.radius + obs.radius), abs=1e-12)


@pytest.mark.parametrize("xi, offset, heading", [(0.6, 0.008, 0.7), (0.9, 0.0, 2.0), (0.45, 0.012, 4.0)])
def test_two_halves_find_at_least_what_the_one_segment_grid_finds(xi, offset, heading):
    """HALVES can take every pose of ONE, so the sampled search over its six
    tendons must find a clearance at least as large as ONE's grid (less the
    grid's resolution: 2.5 mm between tendon lengths)."""
    one = crossings.best_static_clearance(crossing(ONE, xi, offset, heading))
    sc2 = dataclasses.replace(crossing(ONE, xi, offset, heading), robot=HALVES)
    two = crossings.best_static_clearance(sc2)
    assert two >= one - 5e-4, (two, one)


def test_the_search_is_deterministic():
    sc = crossing(HALVES)
    assert crossings.best_static_clearance(sc) == crossings.best_static_clearance(sc)


def test_feasible_crossings_for_two_segments_are_feasible():
    drawn = crossings.random_crossings(2, n=3, robot=HALVES, feasible_only=True)
    assert len(drawn) == 3
    assert all(crossings.best_static_clearance(sc) >= 0.0015 for sc in drawn)


def test_an_arm_with_no_room_is_refused_after_a_bounded_number_of_draws():
    fat = dataclasses.replace(ONE, radius=0.2)
    with pytest.raises(ValueError, match=r"only 0 of 60 random crossings leave a pose .* \(3 asked for\)"):
        crossings.random_crossings(0, n=3, robot=fat, feasible_only=True)
    assert len(crossings.random_crossings(0, n=3, robot=fat, feasible_only=False)) == 3


@pytest.mark.parametrize("n", [-1, crossings.MAX_CROSSINGS + 1, 2.0, True, "3"])
def test_a_bad_number_of_crossings_is_named(n):
    with pytest.raises(ValueError, match=r"the number of crossings must be a whole number in \[0, 10000\]"):
        crossings.random_crossings(0, n=n)


def test_clears_by_is_the_full_grid_verdict_at_its_own_edge():
    """The coarse first pass never changes a verdict: at margin = the full
    grid's best it says yes, one ulp above it says no, for crossings that
    clear by much, barely, and not at all."""
    for sc in crossings.random_crossings(4, n=12, feasible_only=False):
        best = crossings.best_static_clearance(sc)
        assert crossings.clears_by(sc, best)
        assert not crossings.clears_by(sc, float(np.nextafter(best, np.inf)))
        assert crossings.clears_by(sc, 0.0015) == (best >= 0.0015)
