"""The batched engine against the simulation it batches: every run of a batch
gives the metrics of Simulation + metrics.summarize for the same scenario and seed."""

import dataclasses

import numpy as np
import pytest

from continuum import batch, geometry, metrics, scenarios
from continuum.batch import IEKF_TOL, NIS_WINDOW, run_batch, shape_key
from continuum.estimation import TendonEKF
from continuum.params import DEFAULT_D, ObstacleSpec
from continuum.simulation import Simulation

#: Keys that depend on the machine's speed, not on the run.
TIMING_KEYS = ("wall_s", "steps_per_s")
#: Lengths and times are compared to this (m, s); counts and settle times exactly.
TOL = 1e-9


def reference(scenario):
    sim = Simulation(scenario)
    return metrics.summarize(sim.run(), sim.scenario, 1.0)


def assert_same_metrics(got, ref):
    assert set(got) == set(ref)
    for key, want in ref.items():
        if key in TIMING_KEYS:
            continue
        have = got[key]
        if isinstance(want, float) and not key.endswith("settle_s"):
            assert isinstance(have, float), (key, have, want)
            assert abs(have - want) <= TOL * (1.0 + abs(want)), (key, have, want)
        else:
            assert have == want, (key, have, want)


def variant(name, planner, duration, dropout=0.0, **changes):
    sc = scenarios.load_scenario(name)
    return dataclasses.replace(
        sc, planner=planner, duration=duration, sensor=dataclasses.replace(sc.sensor, dropout=dropout), **changes
    )


def several_obstacles(planner, duration):
    """obstacle-mid-x with two more obstacles: one on waypoints, one static near the tip."""
    sc = variant("obstacle-mid-x", planner, duration, dropout=0.1)
    extra = (
        ObstacleSpec(
            radius=0.006,
            position=(-0.06, 0.02, 0.08),
            waypoints=((0.0, -0.06, 0.02, 0.08), (2.0, -0.01, 0.02, 0.08), (5.0, -0.01, -0.05, 0.07)),
        ),
        ObstacleSpec(radius=0.004, position=(0.03, 0.03, 0.1)),
    )
    return dataclasses.replace(sc, obstacles=sc.obstacles + extra)


def check_batch(base, seeds=(0, 1, 2)):
    runs = [dataclasses.replace(base, seed=s) for s in seeds]
    got = run_batch(runs)
    assert len(got) == len(runs)
    refs = [reference(sc) for sc in runs]
    for g, r in zip(got, refs, strict=True):
        assert_same_metrics(g, r)
    return got, refs


def test_ekf_constants_are_tendon_ekf_defaults():
    ekf = TendonEKF(np.full(3, 0.1), 1e-4, 1e-10, 1e-8, 0.025)
    assert ekf.tol == IEKF_TOL
    assert ekf._nis_recent.maxlen == NIS_WINDOW


def test_none_with_dropout_equals_simulation():
    got, _ = check_batch(variant("zero-input", "none", 3.0, dropout=0.3))
    assert all(g["dropout_steps"] > 0 for g in got)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["obstacle-tip", "obstacle-mid-x", "circle"])
def test_paper_equals_simulation(name):
    got, _ = check_batch(variant(name, "paper", 6.0, dropout=0.1))
    assert all(g["dropout_steps"] > 0 for g in got)


@pytest.mark.slow
def test_paper_preset_one_pass_update_equals_simulation():
    check_batch(scenarios.paper_preset(variant("obstacle-mid-y", "paper", 8.0)))


@pytest.mark.slow
def test_paper_collides_on_mid_x_and_matches():
    """A run that collides: the collision count and first collision time match exactly."""
    got, refs = check_batch(variant("obstacle-mid-x", "paper", 10.0), seeds=(0, 1))
    assert all(r["collisions"] > 0 for r in refs)


@pytest.mark.slow
@pytest.mark.parametrize("planner", ["none", "paper"])
def test_several_obstacles_equal_simulation(planner):
    check_batch(several_obstacles(planner, 6.0))


@pytest.mark.slow
def test_mixed_parameters_in_one_batch():
    """Runs with different gains, noise and covariances share a batch."""
    base = variant("obstacle-tip", "paper", 5.0, dropout=0.05)
    runs = [
        dataclasses.replace(base, seed=3, field=dataclasses.replace(base.field, eta=1e-8, rho0=0.03)),
        dataclasses.replace(
            base,
            seed=4,
            sensor=dataclasses.replace(base.sensor, sigma=5e-4, dropout=0.0),
            estimator=dataclasses.replace(base.estimator, R=2.5e-7, iterations=1),
        ),
        dataclasses.replace(base, seed=5, robot=dataclasses.replace(base.robot, speed_max=0.01, process_sigma=1e-6)),
    ]
    for g, sc in zip(run_batch(runs), runs, strict=True):
        assert_same_metrics(g, reference(sc))


@pytest.mark.slow
def test_safe_equals_simulation():
    check_batch(variant("obstacle-mid-y", "safe", 8.0, dropout=0.1), seeds=(0, 1))


@pytest.mark.slow
def test_safe_several_obstacles_equal_simulation():
    check_batch(several_obstacles("safe", 6.0), seeds=(0, 1))


def test_runs_of_different_lengths_share_a_batch():
    """A shorter run stops counting at its own last tick."""
    base = variant("circle", "paper", 3.0)
    runs = [
        dataclasses.replace(base, seed=1, duration=1.5),
        dataclasses.replace(base, seed=2),
        dataclasses.replace(base, seed=3, duration=2.0),
    ]
    got = run_batch(runs)
    assert [g["steps"] for g in got] == [60, 120, 80]
    for g, sc in zip(got, runs, strict=True):
        assert_same_metrics(g, reference(sc))


def test_shapes_must_agree():
    a = variant("obstacle-tip", "paper", 2.0)
    b = dataclasses.replace(a, dt=0.02)
    assert shape_key(a) != shape_key(b)
    with pytest.raises(ValueError, match="must share planner, obstacle count, PSP count and dt"):
        run_batch([a, b])
    with pytest.raises(ValueError, match="must share"):
        run_batch([a, dataclasses.replace(a, obstacles=())])
    with pytest.raises(ValueError, match="at least one scenario"):
        run_batch([])


@pytest.mark.parametrize("name, planner", [("circle", "paper"), ("obstacle-mid-x", "safe"), ("zero-input", "none")])
def test_online_summary_equals_summarize(name, planner):
    from continuum.batch import OnlineSummary

    sc = variant(name, planner, 4.0, dropout=0.2)
    sim = Simulation(sc)
    ticks = sim.run()
    online = OnlineSummary(sc, len(ticks))
    for tk in ticks:
        online.add(tk)
    got = online.summary(sim.scenario, 2.0)
    want = metrics.summarize(ticks, sim.scenario, 2.0)
    assert got["steps_per_s"] == want["steps_per_s"] and got["wall_s"] == want["wall_s"]
    assert_same_metrics(got, want)


def test_cli_run_json_without_out_is_the_online_summary(capsys):
    import json

    from continuum import cli

    assert cli.main(["run", "obstacle-tip", "--planner", "paper", "--duration", "3", "--seed", "4", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    sc = scenarios.with_overrides(
        scenarios.load_scenario("obstacle-tip"), "obstacle-tip", seed=4, planner="paper", duration=3.0
    )
    assert_same_metrics(got, reference(sc))


def test_a_run_does_not_depend_on_its_batch():
    """A run's metrics are the same bits alone and in a batch of runs of other
    lengths (finished runs are dropped from the arrays as the batch goes on)."""
    from continuum import crossings

    pool = crossings.random_crossings(3, n=6, planner="paper")
    runs = [
        dataclasses.replace(
            pool[i % len(pool)],
            seed=i,
            duration=0.5 + 0.125 * i,
            sensor=dataclasses.replace(pool[0].sensor, dropout=0.2 * (i % 2)),
        )
        for i in range(8)
    ]
    together = run_batch(runs)
    assert [g["steps"] for g in together] == [20 + 5 * i for i in range(8)]
    for g, sc in zip(together, runs, strict=True):
        (alone,) = run_batch([sc])
        assert {k: v for k, v in g.items() if k not in TIMING_KEYS} == {
            k: v for k, v in alone.items() if k not in TIMING_KEYS
        }


@pytest.mark.parametrize("planner", ["none", "paper"])
def test_several_segments_run_through_the_simulation_with_its_metrics(planner):
    """Runs of a two-segment arm go one by one through Simulation: the same metrics as
    summarize of the same run, with the arm's segments and rank."""
    runs = [variant("two-segment-mid-x", planner, 1.0, dropout=0.2), variant("two-segment-mid-x", planner, 0.5)]
    got = run_batch(runs)
    for sc, res in zip(runs, got, strict=True):
        ref = reference(sc)
        assert_same_metrics(res, ref)
        assert (res["segments"], res["observability_rank"]) == (2, 6)
    assert shape_key(runs[0]) != shape_key(variant("obstacle-mid-x", planner, 1.0))


def test_the_batched_rank_is_the_simulations_at_a_singular_jacobian():
    """The rank of the one-segment tip Jacobian, taken from the determinant where that
    proves 3, else from the SVD: equal to kinematics.observability's on full-rank,
    singular and non-finite Jacobians."""
    from continuum import kinematics
    from continuum.batch import _rank3

    rng = np.random.default_rng(0)
    qs = 0.1 + rng.uniform(-0.02, 0.02, (50, 3))
    Js = [kinematics.jacobian(q, 1.0) for q in qs]
    Js += [np.outer([1.0, 2.0, 3.0], [0.5, -1.0, 2.0]), np.diag([1.0, 1.0, 0.0]), np.diag([1.0, 1e-17, 1.0])]
    want = [int(np.sum((sv := np.linalg.svd(J, compute_uv=False)) > sv[0] * 3 * np.finfo(float).eps)) for J in Js]
    stacked = np.moveaxis(np.array(Js), 0, -1)  # (3, 3, B), the run axis last
    assert _rank3(stacked).tolist() == want
    assert want[-3:] == [1, 2, 2] and set(want[:-3]) == {3}
    bad = stacked.copy()
    bad[0, 0, 0] = np.nan
    assert _rank3(bad)[0] == 0


def test_batched_closest_points_equal_the_geometry_module():
    """Bent, nearly straight and straight arms; centres all around them, so the
    best sample is inside the arm, at its base, at its tip or far from the two
    samples around x* (the runs that evaluate their own parabola)."""
    rng = np.random.default_rng(1)
    B, d = 600, DEFAULT_D
    q = 0.1 + rng.uniform(-0.03, 0.03, (3, B))
    q[:, :40] = 0.1 + rng.uniform(-1e-7, 1e-7, (3, 40))
    q[:, 40:45] = 0.1
    centres = rng.uniform(-0.15, 0.15, (3, 2, B))
    centres[2] += 0.05
    sd, td = np.full(B, np.sqrt(3.0) * d), np.full(B, 3.0 * d)
    xi, dist = batch.closest_points(q, centres, sd, td)
    for b in range(B):
        want_xi, _, want_dist = geometry.closest_points(q[:, b], centres[:, :, b].T, d)
        np.testing.assert_allclose(dist[:, b], want_dist, rtol=0.0, atol=TOL)
        np.testing.assert_allclose(xi[:, b], want_xi, rtol=0.0, atol=TOL)


def test_initial_estimates_are_the_generators_multivariate_normal():
    factors = {}
    rng = np.random.default_rng(3)
    for t in range(60):
        a = rng.normal(size=(3, 3))
        cov = a @ a.T * 10.0 ** rng.uniform(-8, -3) if t % 2 else np.diag(rng.uniform(1e-8, 1e-4, 3))
        cov = cov if t % 3 else np.diag([1e-6, 2e-6, 3e-6])  # one covariance shared by many runs
        mean = rng.uniform(0.08, 0.12, 3)
        seq = np.random.SeedSequence(t)
        want = np.random.default_rng(seq).multivariate_normal(mean, cov)
        assert np.array_equal(batch._initial_estimate(seq, mean, cov, factors), want)
    assert len(factors) < 60


def test_a_plain_run_does_not_load_the_compiled_kernels():
    """continuum-sim run (and its online summary) stays on numpy: numba (about
    60 MB and 0.1 s to import) is loaded only by the batched engine."""
    import subprocess
    import sys

    code = (
        "import sys, continuum.cli, continuum.online, continuum.simulation\n"
        "from continuum import cli\n"
        "cli.main(['run', 'zero-input', '--duration', '0.1', '--json'])\n"
        "assert 'numba' not in sys.modules, 'numba was imported'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert '"steps": 4' in done.stdout
