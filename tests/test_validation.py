"""One validator for scenario files and live changes (continuum.validation):
values that load but cannot be simulated are refused with the same text in a
file and live, every setter applies its whole change or nothing (checked
against an untouched twin), at most 64 obstacles, and a scenario dumped
after live changes loads again as the same scenario."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import tomllib
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from continuum import kinematics, scenarios, validation
from continuum.params import (
    PLANNERS,
    EstimatorParams,
    FieldParams,
    ObstacleSpec,
    RobotParams,
    SafetyParams,
    SensorParams,
)
from continuum.scenarios import ScenarioError, dump_scenario, load_scenario, parse_scenario
from continuum.simulation import Simulation
from continuum.validation import MAX_OBSTACLES, ParameterError


def _file_error(mapping) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(mapping, "s.toml")
    assert "\n" not in str(info.value)
    return info.value


def _same_problem(mapping, key, live_call, pattern):
    """The file and the live setter refuse the value with the same text."""
    file_error = _file_error(mapping)
    assert file_error.key == key
    assert str(file_error) == f"s.toml: {key}: {file_error.problem}"
    sim = Simulation(load_scenario("obstacle-tip"))
    before = sim.scenario
    with pytest.raises(ValueError, match=pattern) as info:
        live_call(sim)
    assert str(info.value) == f"{key}: {file_error.problem}"
    assert sim.scenario == before


# ---------------------------------------------------------------------------
# the values: legal numbers that could not be simulated or gave nonsense


def test_sensor_sigma_1_8e308_is_refused_in_a_file_and_live():
    # TOML reads 1.8e308 as inf; 1.79e308 is the largest such float
    err = _file_error(tomllib.loads("[sensor]\nsigma = 1.8e308\n"))
    assert (err.key, err.problem) == ("sensor.sigma", "must be a finite number (m); got inf")
    _same_problem(
        {"sensor": {"sigma": 1.79e308}},
        "sensor.sigma",
        lambda s: s.set_sensor(sigma=1.79e308),
        r"^sensor.sigma: must be in \[0, 0.1\] m; got 1.79e\+308$",
    )
    with pytest.raises(ValueError, match=r"^sensor.sigma: must be in \[0, 0.1\] m; got 1e\+308$"):
        Simulation(load_scenario("circle")).set_sensor(sigma=1e308)


def test_safety_damping_1e300_is_refused_in_a_file_and_live():
    _same_problem(
        {"safety": {"damping": 1e300}},
        "safety.damping",
        lambda s: s.set_safety(damping=1e300),
        r"^safety.damping: must be in \[0, 1\]; got 1e\+300$",
    )


def test_huge_process_noise_is_refused_in_a_file_and_live():
    _same_problem(
        {"estimator": {"Q": 1.7e308}},
        "estimator.Q",
        lambda s: s.set_estimator(Q=1.7e308),
        r"^estimator.Q: eigenvalues must lie in \[1e-24, 1\] m\^2",
    )


def test_tiny_d_with_a_bent_q0_is_refused():
    err = _file_error({"robot": {"d": 1e-300, "q0": [0.09, 0.1, 0.11]}})
    assert err.key == "robot.d" and err.problem.startswith("must be in [0.0001, 0.5] m; got 1e-300")


def test_circle_period_below_dt_is_refused():
    err = _file_error({"target": {"circle": {"period": 5e-324}}})
    assert (err.key, err.problem) == ("target.circle.period", "must be at least dt = 0.025 s in magnitude; got 5e-324")
    err = _file_error({"dt": 0.05, "target": {"circle": {"period": -0.04}}})
    assert err.problem == "must be at least dt = 0.05 s in magnitude; got -0.04"
    ok = parse_scenario({"dt": 0.05, "target": {"circle": {"period": -0.05}}})
    assert ok.target.circle.period == -0.05


def test_x0_of_1e300_is_refused():
    err = _file_error({"estimator": {"x0": [1e300, 0.1, 0.1]}})
    assert (err.key, err.problem) == ("estimator.x0[0]", "must be in (0, 5] m; got 1e+300")


@pytest.mark.parametrize(
    "mapping,key",
    [
        ({"obstacles": [{"radius": 1e300}]}, "obstacles[0].radius"),
        ({"robot": {"radius": 1e300}}, "robot.radius"),
        ({"target": {"circle": {"radius": 1e300}}}, "target.circle.radius"),
    ],
)
def test_radius_of_1e300_is_refused(mapping, key):
    err = _file_error(mapping)
    assert err.key == key and err.problem.endswith("got 1e+300")


@pytest.mark.parametrize(
    "mapping,key",
    [
        ({"target": {"position": [0.0, 1e300, 0.1]}}, "target.position[1]"),
        ({"obstacles": [{"position": [1e300, 0.0, 0.1]}]}, "obstacles[0].position[0]"),
        (
            {"obstacles": [{"waypoints": [[0.0, 0.0, 0.0, 0.1], [1.0, 0.0, 0.0, 1e300]]}]},
            "obstacles[0].waypoints[1][3]",
        ),
        ({"target": {"circle": {"center": [0.0, 0.0, -1e300]}}}, "target.circle.center[2]"),
    ],
)
def test_positions_of_1e300_are_refused(mapping, key):
    err = _file_error(mapping)
    assert err.key == key and err.problem in ("must be in [-5, 5] m; got 1e+300", "must be in [-5, 5] m; got -1e+300")


def test_a_seed_of_4300_digits_is_one_line_not_a_traceback():
    err = _file_error({"seed": 10**4300})
    assert err.key == "seed"
    assert err.problem == "must be an integer in [0, 9223372036854775807]; got an integer of about 4301 digits"
    assert _file_error({"seed": 2**63}).key == "seed"
    assert parse_scenario({"seed": 2**63 - 1}).seed == 2**63 - 1
    sim = Simulation(load_scenario("circle"))
    with pytest.raises(
        ValueError,
        match=r"^seed: must be an integer in \[0, 9223372036854775807\]; got an integer of about 4301 digits$",
    ):
        sim.reset(seed=10**4300)
    assert sim.seed == 0


def test_every_refusal_is_a_value_error():
    assert issubclass(ScenarioError, ValueError) and issubclass(ParameterError, ValueError)


def test_the_bend_the_length_limits_allow_is_at_most_a_full_turn():
    """The largest bend kappa ell over [q_min, q_max]^3 (measured with the
    kinematics on a grid) is the one the rule computes; past a full turn the
    file is refused."""
    q_min, q_max, d = 0.08, 0.12, 0.0134
    grid = np.linspace(q_min, q_max, 9)
    q = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
    kappa, _, ell = kinematics.config_from_tendons(q, d)
    assert float(np.max(kappa * ell)) == pytest.approx(2 * (q_max - q_min) / (3 * d), rel=1e-12)
    # 2 * 0.04 / (3 d) = 2 pi at d = 0.04 / (3 pi)
    edge = 0.04 / (3 * math.pi)
    assert parse_scenario({"robot": {"d": edge * 1.001}}).robot.d == edge * 1.001
    err = _file_error({"robot": {"d": edge * 0.999}})
    assert err.key == "robot.d" and "at most 6.283 rad (one full turn)" in err.problem


def test_builtins_stay_valid_and_unchanged_by_the_normal_form():
    for name in scenarios.builtin_names():
        sc = load_scenario(name)
        assert validation.check_scenario(sc) == sc
        assert parse_scenario(tomllib.loads(dump_scenario(sc)), "again") == sc


def test_rule_text_describes_a_rule():
    assert validation.rule_text("sensor.sigma") == "a number in [0, 0.1] m"
    assert validation.rule_text("obstacles[3].position") == "3 numbers [x, y, z], each in [-5, 5] m"
    with pytest.raises(ParameterError, match=r"^robot.colour: unknown parameter$"):
        validation.rule_for("robot.colour")


# ---------------------------------------------------------------------------
# file and live agree


def test_eta_zero_is_accepted_in_a_file_and_live():
    assert parse_scenario({"field": {"eta": 0}}).field.eta == 0.0
    sim = Simulation(load_scenario("obstacle-tip"))
    sim.set_field(eta=0)
    assert sim.scenario.field.eta == 0.0 and sim.planner.field.eta == 0.0


def test_hull_lateral_stays_a_bool_and_round_trips():
    sim = Simulation(load_scenario("obstacle-tip"))
    sim.set_safety(hull_lateral=False)
    assert sim.scenario.safety.hull_lateral is False
    again = parse_scenario(tomllib.loads(dump_scenario(sim.scenario)), "dumped")
    assert again == sim.scenario
    with pytest.raises(ValueError, match=r"^safety.hull_lateral: must be true or false; got 0 \(an integer\)$"):
        sim.set_safety(hull_lateral=0)
    with pytest.raises(ValueError, match=r"^safety.margin: must be a number \(m\); got True \(a boolean\)$"):
        sim.set_safety(margin=True)


def test_round_trip_after_live_changes():
    sim = Simulation(load_scenario("obstacle-mid-x"))
    sim.run(steps=3)
    sim.set_field(psp=np.array([1.0, 0.5, 0.25]), c=np.float64(3.0), eta=1e-8)
    sim.set_estimator(Q=np.diag([1e-10, 2e-10, 3e-10]), R=np.float64(2e-8))
    sim.set_sensor(sigma=2e-4, dropout=0.1)
    sim.set_safety(margin=0.002, hull_lateral=False, lookahead=3)
    sim.set_planner("paper")
    sim.add_obstacle(ObstacleSpec(radius=0.004, position=np.array([0.0, 0.05, 0.06]), velocity=[0.0, -0.01, 0.0]))
    sim.add_obstacle(
        ObstacleSpec(
            radius=0.003, position=(0.05, 0.0, 0.09), waypoints=((0.0, 0.05, 0.0, 0.09), (2.0, -0.05, 0.0, 0.09))
        )
    )
    sc = sim.scenario
    assert sc.field.psp == (1.0, 0.5, 0.25) and isinstance(sc.field.psp, tuple)
    assert sc.estimator.Q == ((1e-10, 0.0, 0.0), (0.0, 2e-10, 0.0), (0.0, 0.0, 3e-10))
    assert type(sc.field.c) is float and type(sc.estimator.R) is float
    again = parse_scenario(tomllib.loads(dump_scenario(sc)), "dumped", sc.name)
    assert again == sc
    # and the same meaning: a fresh run of either gives the same ticks
    a, b = Simulation(sc).run(steps=15), Simulation(again).run(steps=15)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.q_est, y.q_est)
        np.testing.assert_array_equal(x.obstacle_positions, y.obstacle_positions)


# ---------------------------------------------------------------------------
# obstacles: waypoints, NaN, at most 64


def test_add_obstacle_with_bad_waypoints_changes_nothing():
    sim = Simulation(load_scenario("obstacle-tip"))
    before = sim.scenario
    bad = ObstacleSpec(position=(0.0, 0.0, 0.1), waypoints=((0.0, 0.0, 0.0, 0.1), (0.0, 0.01, 0.0, 0.1)))
    with pytest.raises(ValueError, match=r"^obstacles\[1\].waypoints\[1\]: times must increase strictly"):
        sim.add_obstacle(bad)
    assert sim.scenario == before and len(sim.obstacles) == 1
    with pytest.raises(ValueError, match=r"^obstacles\[1\].waypoints\[0\]\[2\]: must be a finite number"):
        sim.add_obstacle(ObstacleSpec(position=(0.0, 0.0, 0.1), waypoints=((0.0, 0.0, math.nan, 0.1),)))
    with pytest.raises(ValueError, match=r"^obstacles\[1\].position\[1\]: must be a finite number"):
        sim.add_obstacle(ObstacleSpec(position=(0.0, math.nan, 0.1)))
    with pytest.raises(ValueError, match=r"^obstacles\[1\]: must be an ObstacleSpec; got None"):
        sim.add_obstacle(None)
    assert sim.scenario == before and len(sim.obstacles) == 1


def test_a_nan_waypoint_in_a_file_is_refused():
    err = _file_error({"obstacles": [{"waypoints": [[0.0, 0.0, 0.0, 0.1], [1.0, float("nan"), 0.0, 0.1]]}]})
    assert err.key == "obstacles[0].waypoints[1][1]" and "finite" in err.problem


def _obstacles(n):
    return [{"position": [0.05 + 0.001 * i, 0.0, 0.09]} for i in range(n)]


def test_at_most_64_obstacles_in_a_file():
    assert len(parse_scenario({"obstacles": _obstacles(MAX_OBSTACLES)}).obstacles) == 64
    err = _file_error({"obstacles": _obstacles(MAX_OBSTACLES + 1)})
    assert (err.key, err.problem) == ("obstacles", "at most 64 obstacles are allowed; got 65")


def test_at_most_64_obstacles_live():
    sim = Simulation(load_scenario("obstacle-tip"))
    for i in range(MAX_OBSTACLES - 1):
        assert sim.add_obstacle(ObstacleSpec(position=(0.05, 0.001 * i, 0.09))) == i + 1
    before = sim.scenario
    with pytest.raises(ValueError, match=r"^obstacles: at most 64 obstacles are allowed; there are 64$"):
        sim.add_obstacle(ObstacleSpec())
    assert sim.scenario == before and len(sim.obstacles) == 64
    sim.step()
    with pytest.raises(ValueError, match=r"^obstacles: at most 64"):
        sim.reset(scenario=dataclasses.replace(before, obstacles=before.obstacles + (ObstacleSpec(),)))


# ---------------------------------------------------------------------------
# reset and construction


def test_reset_with_an_invalid_scenario_changes_nothing():
    sim = Simulation(load_scenario("circle"))
    sim.run(steps=5)
    before, k, q_est = sim.scenario, sim.k, sim.ekf.x
    bad = dataclasses.replace(before, sensor=dataclasses.replace(before.sensor, sigma=math.nan))
    with pytest.raises(ValueError, match=r"^sensor.sigma: must be a finite number \(m\); got nan$"):
        sim.reset(scenario=bad)
    assert sim.scenario == before and sim.k == k
    np.testing.assert_array_equal(sim.ekf.x, q_est)
    sim.reset()
    assert sim.k == 0
    with pytest.raises(ValueError, match=r"^scenario: must be a Scenario; got 'circle'"):
        sim.reset(scenario="circle")
    with pytest.raises(ValueError, match=r"^seed: must be an integer"):
        sim.reset(seed=1.5)
    with pytest.raises(ValueError, match=r"^robot.d: must be in"):
        Simulation(dataclasses.replace(before, robot=dataclasses.replace(before.robot, d=1e-300)))


def test_run_steps_are_checked():
    sim = Simulation(load_scenario("circle"))
    with pytest.raises(ValueError, match=r"^steps: must be an integer; got 1e\+300 \(a float\)$"):
        sim.run(steps=1e300)
    with pytest.raises(ValueError, match=r"^steps: must be an integer in \[0, 10000000\]; got 100000000000000000000$"):
        sim.run(steps=10**20)
    assert sim.k == 0


# ---------------------------------------------------------------------------
# property: a bad value raises ValueError and changes nothing


_NAN = float("nan")
_BAD_SCALARS = st.one_of(
    st.sampled_from(
        [
            _NAN,
            math.inf,
            -math.inf,
            1e300,
            -1e300,
            1.7e308,
            10**400,
            -(10**400),
            None,
            "0.01",
            b"x",
            {},
            object(),
            complex(0.01, 0.0),
            np.float64(_NAN),
        ]
    ),
    st.floats(min_value=2e7, allow_infinity=True),
    st.floats(max_value=-2e7, allow_infinity=True),
    st.integers(min_value=2**63, max_value=10**30),
    st.integers(max_value=-(10**8), min_value=-(10**30)),
)
_BAD_ARRAYS = st.sampled_from(
    [
        [],
        [_NAN] * 3,
        [1e300] * 3,
        [None] * 3,
        ["0.1"] * 3,
        [[0.0, 0.0]] * 3,
        np.zeros((3, 2)),
        np.full(3, np.nan),
        np.full((3, 3), 1e300),
        [[1e-8, 0.0, 0.0], [0.0, _NAN, 0.0], [0.0, 0.0, 1e-8]],
        [0.1, "x", 0.1],
    ]
)
_BAD = st.one_of(_BAD_SCALARS, _BAD_ARRAYS)

_SAFETY_NAMES = [f.name for f in dataclasses.fields(SafetyParams)]


def _calls():
    """(description, call(sim, bad)) pairs: each passes one bad value to the library."""

    def replace_in(table, name):
        def call(sim, bad):
            record = dataclasses.replace(getattr(sim.scenario, table), **{name: bad})
            sim.reset(scenario=dataclasses.replace(sim.scenario, **{table: record}))

        return call

    calls = [
        ("set_planner", lambda s, v: s.set_planner(v)),
        ("set_target", lambda s, v: s.set_target(v)),
        ("set_obstacle_position", lambda s, v: s.set_obstacle_position(0, v)),
        ("set_obstacle_position index", lambda s, v: s.set_obstacle_position(v, (0.05, 0.0, 0.09))),
        ("set_obstacle_motion", lambda s, v: s.set_obstacle_motion(0, v)),
        ("set_obstacle_motion velocity", lambda s, v: s.set_obstacle_motion(0, "velocity", v)),
        ("remove_obstacle", lambda s, v: s.remove_obstacle(v)),
        ("add_obstacle", lambda s, v: s.add_obstacle(v)),
        ("reset seed", lambda s, v: s.reset(seed=v)),
        ("reset scenario", lambda s, v: s.reset(scenario=v)),
        ("run steps", lambda s, v: s.run(steps=v)),
        ("set_field unknown", lambda s, v: s.set_field(gain=0.5)),
    ]
    for name in ("c", "eta", "rho0", "psp"):
        calls.append((f"set_field {name}", lambda s, v, n=name: s.set_field(**{n: v})))
        calls.append((f"reset field.{name}", replace_in("field", name)))
    for name in _SAFETY_NAMES:
        calls.append((f"set_safety {name}", lambda s, v, n=name: s.set_safety(**{n: v})))
    for name in ("Q", "R"):
        calls.append((f"set_estimator {name}", lambda s, v, n=name: s.set_estimator(**{n: v})))
    for name in ("sigma", "dropout"):
        calls.append((f"set_sensor {name}", lambda s, v, n=name: s.set_sensor(**{n: v})))
    for name in ("radius", "position", "velocity", "waypoints"):
        calls.append(
            (f"add_obstacle {name}", lambda s, v, n=name: s.add_obstacle(dataclasses.replace(ObstacleSpec(), **{n: v})))
        )
    for table, names in (
        ("robot", ("d", "radius", "q0", "q_min", "q_max", "speed_max", "process_sigma")),
        ("estimator", ("Q", "R", "P0", "x0", "iterations")),
        ("sensor", ("sigma", "dropout")),
    ):
        calls += [(f"reset {table}.{name}", replace_in(table, name)) for name in names]
    calls += [
        (f"reset {name}", lambda s, v, n=name: s.reset(scenario=dataclasses.replace(s.scenario, **{n: v})))
        for name in ("name", "duration", "dt", "seed", "planner", "target", "obstacles")
    ]
    return calls


# None means "leave unchanged" for these, so it is not a bad value there
_NONE_IS_VALID = {
    "set_obstacle_motion velocity",
    "reset seed",
    "reset scenario",
    "run steps",
    "add_obstacle waypoints",
    "set_estimator Q",
    "set_estimator R",
    "set_sensor sigma",
    "set_sensor dropout",
    "reset target",
}
_CALLS = _calls()


def _valid_there(label, value) -> bool:
    """The few pool values that are valid for one call: None (leave unchanged),
    an empty obstacle list, any string as a name."""
    return (
        (value is None and label in _NONE_IS_VALID)
        or (label == "reset obstacles" and isinstance(value, list) and value == [])
        or (label == "reset name" and isinstance(value, str))
    )


@pytest.fixture(scope="module")
def running():
    """The safe planner past its convergence gate, with an obstacle near."""
    sim = Simulation(load_scenario("obstacle-tip"), seed=5)
    sim.run(steps=14)
    return sim


def _assert_twins(a: Simulation, b: Simulation, steps: int = 5) -> None:
    assert a.scenario == b.scenario and a.k == b.k and len(a.obstacles) == len(b.obstacles)
    for _ in range(steps):
        x, y = a.step(), b.step()
        np.testing.assert_array_equal(x.q_true, y.q_true)
        np.testing.assert_array_equal(x.q_est, y.q_est)
        np.testing.assert_array_equal(x.P, y.P)
        np.testing.assert_array_equal(x.u, y.u)
        np.testing.assert_array_equal(x.obstacle_positions, y.obstacle_positions)


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(call=st.sampled_from(_CALLS), bad=_BAD)
def test_a_bad_value_raises_value_error_and_changes_nothing(running, call, bad):
    label, apply = call
    if _valid_there(label, bad):
        return
    sim, twin = copy.deepcopy(running), copy.deepcopy(running)
    with pytest.raises(ValueError) as info:
        apply(sim, bad)
    text = str(info.value)
    assert "\n" not in text and ": " in text, text
    _assert_twins(sim, twin)


def test_every_call_of_the_property_is_reached(running):
    """Each call refuses one plain bad value (so the property is not vacuous)."""
    for label, apply in _CALLS:
        sim = copy.deepcopy(running)
        with pytest.raises(ValueError):
            apply(sim, math.nan if label != "set_field unknown" else 0.5)


# ---------------------------------------------------------------------------
# fuzz: a mapping with random values for real keys loads into a runnable
# scenario or is refused with one line


_ANY = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from(
        [0, 1, -1, 0.0, 1e-300, 5e-324, 1e300, 1.7e308, 0.1, 0.05, 0.012, True, "random", "safe", "x", None]
    ),
    st.lists(st.floats(min_value=-0.2, max_value=0.2), min_size=0, max_size=5),
    st.lists(st.lists(st.floats(min_value=-0.2, max_value=1.0), min_size=3, max_size=4), min_size=1, max_size=4),
    st.dictionaries(
        st.sampled_from(["radius", "center", "period", "x"]), st.floats(min_value=-1, max_value=1), max_size=2
    ),
)
_RECORD_OF = {
    "robot": RobotParams(),
    "estimator": EstimatorParams(),
    "sensor": SensorParams(),
    "field": FieldParams(),
    "safety": SafetyParams(),
    "obstacles": ObstacleSpec(),
}
_MULTI_SEGMENT = {"segments", "points"}  # the multi-segment keys have tests of their own
_FIELDS = {
    table: [f.name for f in dataclasses.fields(record) if f.name not in _MULTI_SEGMENT]
    for table, record in _RECORD_OF.items()
}
_FIELDS["target"] = ["position", "circle"]


def _scaled(value):
    """Values near a valid one: the value, or floats scaled by 0.5 .. 2."""
    if isinstance(value, bool) or isinstance(value, str):
        return st.just(value)
    if isinstance(value, float):
        return st.one_of(st.just(value), st.floats(0.5, 2.0).map(lambda f: value * f))
    if isinstance(value, int):
        return st.integers(max(0, value - 2), value + 2)
    if isinstance(value, tuple):
        return st.tuples(*[_scaled(v) for v in value]).map(list)
    raise AssertionError(value)


_NEAR = {
    ("target", "position"): _scaled((0.01, 0.01, 0.097)),
    ("target", "circle"): st.fixed_dictionaries(
        {}, optional={"center": _scaled((0.0, 0.01, 0.09)), "radius": _scaled(0.015), "period": _scaled(-5.0)}
    ),
    ("obstacles", "waypoints"): st.just([[0.0, 0.05, 0.0, 0.09], [2.0, -0.05, 0.0, 0.09]]),
    ("obstacles", "velocity"): _scaled((-0.01, 0.002, 0.0)),
    ("robot", "segments"): st.lists(
        st.fixed_dictionaries(
            {},
            optional={
                "d": _scaled(0.0134),
                "q0": _scaled((0.1, 0.1, 0.1)),
                "q_min": _scaled(0.08),
                "q_max": _scaled(0.12),
            },
        ),
        min_size=1,
        max_size=3,
    ),
    ("sensor", "points"): st.lists(st.floats(0.0, 3.0), min_size=1, max_size=3),
}


def _value(table, name):
    """Mostly a plausible value of the field, sometimes anything."""
    near = _NEAR.get((table, name))
    if near is None:
        near = _scaled(getattr(_RECORD_OF[table], name))
    return st.one_of(near, near, near, _ANY)


@st.composite
def _mappings(draw):
    mapping = {}
    top = {
        "duration": _scaled(2.0),
        "dt": _scaled(0.025),
        "seed": st.integers(0, 10),
        "planner": st.sampled_from(PLANNERS),
    }
    for key in draw(st.lists(st.sampled_from(sorted(top)), unique=True, max_size=3)):
        mapping[key] = draw(st.one_of(top[key], top[key], _ANY))
    for table in draw(st.lists(st.sampled_from(sorted(_FIELDS)), unique=True, max_size=3)):
        if table == "obstacles":
            continue
        names = draw(st.lists(st.sampled_from(_FIELDS[table]), unique=True, min_size=1, max_size=3))
        mapping[table] = {name: draw(_value(table, name)) for name in names}
    if draw(st.booleans()):
        mapping["obstacles"] = [
            {
                name: draw(_value("obstacles", name))
                for name in draw(
                    st.lists(st.sampled_from(["radius", "position", "velocity", "waypoints"]), unique=True, max_size=2)
                )
            }
            for _ in range(draw(st.integers(0, 2)))
        ]
    return mapping


@settings(max_examples=120, deadline=None)
@given(mapping=_mappings())
def test_fuzzed_values_load_into_a_runnable_scenario_or_one_line(mapping):
    try:
        sc = parse_scenario(mapping, "fuzz.toml")
    except ScenarioError as exc:
        text = str(exc)
        assert text.startswith("fuzz.toml: ") and "\n" not in text and exc.key
        event("refused")
        return
    event("loaded")
    assert validation.check_scenario(sc) == sc
    sim = Simulation(sc)
    for tick in sim.run(steps=3):
        assert np.all(np.isfinite(tick.q_true)) and np.all(np.isfinite(tick.q_est)) and np.all(np.isfinite(tick.P))
        assert tick.clearance_true is None or math.isfinite(tick.clearance_true)
