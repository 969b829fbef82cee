"""The closed loop with several segments: sizes, trackers, limits, recordings and the CLI."""

import dataclasses
import io
import json

import numpy as np
import pytest

from continuum import kinematics, scenarios
from continuum.cli import main
from continuum.params import ObstacleSpec, RobotParams, Scenario, SegmentParams, SensorParams
from continuum.recorder import Recorder, read_csv
from continuum.simulation import Simulation


def two_segments(points=None, planner="none", **robot):
    segs = (SegmentParams(q0=(0.05, 0.05, 0.05), q_min=0.04, q_max=0.06),) * 2
    return Scenario(
        name="two",
        duration=1.0,
        planner=planner,
        robot=RobotParams(segments=segs, **robot),
        sensor=SensorParams(points=points),
        obstacles=(ObstacleSpec(position=(0.04, 0.0, 0.05)),),
    )


def test_a_tick_of_two_segments_has_every_size_right():
    sim = Simulation(two_segments())
    tick = sim.step()
    assert tick.q_true.shape == tick.q_est.shape == tick.u.shape == (6,)
    assert tick.P.shape == (6, 6)
    assert tick.measurements.shape == (2, 3)
    assert tick.observability_rank == 6
    np.testing.assert_array_equal(tick.tip_true, kinematics.position(tick.q_true, 2.0))
    # the tip tracker is the second: its reading is the tip's, within a few sigma
    np.testing.assert_array_equal(tick.tip_meas, tick.measurements[1])
    assert np.linalg.norm(tick.measurements[0] - kinematics.position(tick.q_true, 1.0)) < 1e-3
    # clearance over both segments: the obstacle at the junction's height
    assert tick.clearance_xi == pytest.approx(1.0, abs=0.05)
    assert tick.clearance_true == pytest.approx(0.04 - 0.012 - 0.005, abs=1e-6)


def test_measurements_are_the_true_points_plus_the_configured_noise():
    sigma = 1e-4
    sim = Simulation(dataclasses.replace(two_segments(), duration=10.0))
    errs = []
    for _ in range(200):
        tick = sim.step()
        truth = kinematics.position(tick.q_true, np.array([1.0, 2.0]))
        errs.append(tick.measurements - truth)
    errs = np.array(errs).reshape(-1)
    # 1200 draws: the sample std within 10 % of sigma (a 5-sigma band for the chi-square spread)
    assert np.std(errs) == pytest.approx(sigma, rel=0.1)
    assert abs(np.mean(errs)) < 5 * sigma / np.sqrt(errs.size)


def test_a_tip_only_tracker_on_two_segments_is_rank_3_and_the_cli_warns(tmp_path):
    sim = Simulation(two_segments(points=(2.0,)))
    tick = sim.step()
    assert tick.observability_rank == 3 and tick.observability_cond == float("inf")
    assert tick.measurements.shape == (1, 3)
    path = tmp_path / "tip-only.toml"
    path.write_text(scenarios.dump_scenario(dataclasses.replace(two_segments(points=(2.0,)), duration=0.1)))
    out, err = io.StringIO(), io.StringIO()
    assert main(["run", str(path), "--json"], stdout=out, stderr=err) == 0
    assert "observe rank 3 of 6" in err.getvalue()
    summary = json.loads(out.getvalue())
    assert summary["segments"] == 2 and summary["observability_rank"] == 3


def test_no_tracker_at_the_tip_means_no_tip_reading():
    tick = Simulation(two_segments(points=(1.0,))).step()
    assert tick.tip_meas is None and tick.measurements.shape == (1, 3)


def test_each_segment_stops_at_its_own_length_limits():
    segs = (
        SegmentParams(q0=(0.05, 0.05, 0.05), q_min=0.045, q_max=0.052),
        SegmentParams(q0=(0.05, 0.05, 0.05), q_min=0.04, q_max=0.06),
    )
    sc = Scenario(name="limits", duration=1.0, planner="none", robot=RobotParams(segments=segs, process_sigma=0.01))
    sim = Simulation(sc)
    at_limit = 0
    for _ in range(200):
        sim.step()
        assert np.all(sim.q_true[:3] >= 0.045) and np.all(sim.q_true[:3] <= 0.052)
        assert np.all(sim.q_true[3:] >= 0.04) and np.all(sim.q_true[3:] <= 0.06)
        at_limit += int(np.sum((sim.q_true[:3] == 0.052) | (sim.q_true[:3] == 0.045)))
    assert at_limit > 0  # the noise did push the first segment onto its own limits


def test_live_covariances_are_sized_by_the_arm_and_its_trackers():
    sim = Simulation(two_segments())
    sim.set_estimator(R=np.diag([1e-8] * 6).tolist(), Q=1e-10)
    np.testing.assert_array_equal(sim.ekf.R, np.diag([1e-8] * 6))
    before = sim.ekf.R
    with pytest.raises(ValueError, match="R"):
        sim.set_estimator(R=np.eye(3).tolist())
    np.testing.assert_array_equal(sim.ekf.R, before)


def test_a_two_segment_recording_round_trips_through_csv(tmp_path):
    sim = Simulation(dataclasses.replace(two_segments(), duration=0.25))
    rec = Recorder()
    for tick in sim.run():
        rec.append(tick)
    arrays = rec.arrays()
    assert arrays["q_true"].shape == (10, 6) and arrays["P_diag"].shape == (10, 6)
    back = read_csv(rec.save_csv(tmp_path / "ts.csv"))
    for name, want in arrays.items():
        np.testing.assert_array_equal(back[name], want, err_msg=name)


def test_a_recording_keeps_one_arm():
    rec = Recorder()
    rec.append(Simulation(two_segments()).step())
    with pytest.raises(ValueError, match="keeps one arm: this tick has 3 tendons, the first had 6"):
        rec.append(Simulation(Scenario(duration=1.0, planner="none")).step())


def test_reset_switches_between_one_and_three_segments():
    sim = Simulation(Scenario(duration=1.0, planner="none"))
    three = scenarios.load_scenario("three-segment-mid-x")
    sim.reset(scenario=dataclasses.replace(three, planner="none"))
    assert sim.step().q_true.shape == (9,)
    sim.reset(scenario=Scenario(duration=1.0, planner="none"))
    assert sim.step().q_true.shape == (3,)


def test_a_wrong_sized_initial_estimate_is_refused_and_changes_nothing():
    sim = Simulation(two_segments())
    bad = dataclasses.replace(
        two_segments(), estimator=dataclasses.replace(two_segments().estimator, x0=(0.05, 0.05, 0.05))
    )
    with pytest.raises(ValueError, match="x0"):
        sim.reset(scenario=bad)
    assert sim.scenario == two_segments() and sim.q_true.shape == (6,)
