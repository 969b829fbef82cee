"""The N-segment schema: SegmentParams and the effective values of RobotParams,
[[robot.segments]] and [sensor] points in scenario files, the sizes that follow
from N segments and M trackers (x0, Q, P0: 3N; R: 3M; psp in (0, N]; points in
[0, N]) in files and in live changes, dump/load round trips, and the
single-segment files of today loading exactly as before."""

from __future__ import annotations

import copy
import dataclasses
import io
import re

import pytest
import tomllib
from hypothesis import given, settings
from hypothesis import strategies as st

from continuum import scenarios, validation
from continuum.cli import main
from continuum.params import (
    DEFAULT_D,
    CircleTarget,
    EstimatorParams,
    FieldParams,
    ObstacleSpec,
    RobotParams,
    SafetyParams,
    Scenario,
    SegmentParams,
    SensorParams,
    TargetSpec,
    default_psp,
    sensor_points,
)
from continuum.scenarios import ScenarioError, load_scenario, parse_scenario
from continuum.validation import ParameterError, Sizes, sizes_of

# the example of the issue (section 4): two 50 mm segments, a tracker at each end
TWO_SEGMENTS = """\
[robot]
radius = 0.012          # shared by all segments
speed_max = 0.02
process_sigma = 0.0

[[robot.segments]]      # base first
d = 0.0134
q0 = [0.05, 0.05, 0.05]
q_min = 0.04
q_max = 0.06

[[robot.segments]]
d = 0.0134
q0 = [0.05, 0.05, 0.05]
q_min = 0.04
q_max = 0.06

[sensor]
sigma = 1e-4
points = [1.0, 2.0]     # xi of each tracker
"""

SHORT = SegmentParams(d=0.0134, q0=(0.05, 0.05, 0.05), q_min=0.04, q_max=0.06)


def _write(tmp_path, text, name="seg.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _diag(n, value):
    return tuple(tuple(value if i == j else 0.0 for j in range(n)) for i in range(n))


def _toml_matrix(n, value):
    """n x n, ``value`` on the diagonal, as a TOML array."""
    rows = ("[" + ", ".join(repr(value if i == j else 0.0) for j in range(n)) + "]" for i in range(n))
    return "[" + ", ".join(rows) + "]"


def _two(extra=""):
    """A two-segment file with default segments, plus ``extra``."""
    return "[[robot.segments]]\n[[robot.segments]]\n" + extra


# ---------------------------------------------------------------------------
# the records


def test_segment_params_defaults_are_todays_single_segment():
    seg, robot = SegmentParams(), RobotParams()
    assert (seg.d, seg.q0, seg.q_min, seg.q_max) == (DEFAULT_D, (0.1, 0.1, 0.1), 0.08, 0.12)
    assert (seg.d, seg.q0, seg.q_min, seg.q_max) == (robot.d, robot.q0, robot.q_min, robot.q_max)


def test_robot_without_segments_is_one_segment_of_its_own_fields():
    robot = RobotParams(d=0.01, q0=(0.09, 0.1, 0.11), q_min=0.07, q_max=0.13)
    assert robot.segments == ()
    assert robot.n_segments == 1
    assert robot.segment_list == (SegmentParams(d=0.01, q0=(0.09, 0.1, 0.11), q_min=0.07, q_max=0.13),)
    assert robot.ds == (0.01,)
    assert robot.q0_all == (0.09, 0.1, 0.11)
    assert robot.q_min_all == (0.07, 0.07, 0.07)
    assert robot.q_max_all == (0.13, 0.13, 0.13)


def test_robot_with_segments_ignores_its_own_fields():
    base = SegmentParams(d=0.01, q0=(0.09, 0.1, 0.11), q_min=0.07, q_max=0.13)
    robot = RobotParams(d=0.02, q0=(0.1, 0.1, 0.1), segments=(base, SHORT, SegmentParams()))
    assert robot.n_segments == 3
    assert robot.segment_list == (base, SHORT, SegmentParams())
    assert robot.ds == (0.01, 0.0134, DEFAULT_D)
    assert robot.q0_all == (0.09, 0.1, 0.11, 0.05, 0.05, 0.05, 0.1, 0.1, 0.1)
    assert robot.q_min_all == (0.07,) * 3 + (0.04,) * 3 + (0.08,) * 3
    assert robot.q_max_all == (0.13,) * 3 + (0.06,) * 3 + (0.12,) * 3


def test_default_psp_is_the_papers_three_per_segment_tip_first():
    assert default_psp(1) == (1.0, 2.0 / 3.0, 1.0 / 3.0) == FieldParams().psp
    assert default_psp(2) == (2.0, 5.0 / 3.0, 4.0 / 3.0, 1.0, 2.0 / 3.0, 1.0 / 3.0)


@given(n=st.integers(1, 8))
def test_default_psp_of_any_n(n):
    psp = default_psp(n)
    assert len(psp) == 3 * n and psp[0] == float(n)
    assert all(a > b for a, b in zip(psp[:-1], psp[1:], strict=True))  # tip first, towards the base
    assert all(0.0 < x <= n for x in psp)
    for k in range(1, n + 1):  # k, k - 1/3, k - 2/3 on segment k
        assert psp[3 * (n - k) : 3 * (n - k) + 3] == pytest.approx((k, k - 1 / 3, k - 2 / 3), abs=1e-15)
    validation.check_value("field.psp", psp, Sizes(segments=n))  # inside (0, N] and short enough


def test_sensor_points_default_to_every_segments_end():
    one = Scenario()
    three = Scenario(robot=RobotParams(segments=(SegmentParams(),) * 3))
    assert SensorParams().points is None
    assert sensor_points(one) == (1.0,)
    assert sensor_points(three) == (1.0, 2.0, 3.0)
    given_points = dataclasses.replace(three, sensor=SensorParams(points=(0.5, 3.0)))
    assert sensor_points(given_points) == (0.5, 3.0)


def test_sizes_of_a_scenario():
    two = Scenario(robot=RobotParams(segments=(SHORT, SHORT)))
    assert sizes_of(None) == Sizes() == Sizes(segments=1, points=1)
    assert sizes_of(Scenario()) == Sizes(1, 1)
    assert sizes_of(two) == Sizes(2, 2)
    assert sizes_of(dataclasses.replace(two, sensor=SensorParams(points=(2.0,)))) == Sizes(2, 1)
    assert sizes_of(Sizes(3, 4)) == Sizes(3, 4)
    with pytest.raises(ParameterError, match=r"^context: must be a Scenario, a Sizes or None; got 'x' \(a string\)$"):
        sizes_of("x")


# ---------------------------------------------------------------------------
# files that load


def test_the_issues_two_segment_example(tmp_path):
    sc = load_scenario(_write(tmp_path, TWO_SEGMENTS))
    assert sc.robot == RobotParams(radius=0.012, speed_max=0.02, process_sigma=0.0, segments=(SHORT, SHORT))
    assert sc.robot.n_segments == 2 and sc.robot.q0_all == (0.05,) * 6
    assert sc.sensor == SensorParams(sigma=1e-4, points=(1.0, 2.0))
    assert sc.field == FieldParams(psp=default_psp(2))  # psp not given: three per segment
    assert sc.estimator == EstimatorParams()


def test_segment_keys_take_their_defaults(tmp_path):
    sc = load_scenario(_write(tmp_path, _two() + "d = 0.01\n"))
    assert sc.robot.segments == (SegmentParams(), SegmentParams(d=0.01))
    assert sc.sensor.points is None and sensor_points(sc) == (1.0, 2.0)


def test_a_given_psp_is_kept_and_one_segment_keeps_todays_psp(tmp_path):
    sc = load_scenario(_write(tmp_path, _two("[field]\npsp = [2.0, 1.5, 0.5]\n")))
    assert sc.field.psp == (2.0, 1.5, 0.5)
    one = load_scenario(_write(tmp_path, "[[robot.segments]]\nd = 0.012\n", "one.toml"))
    assert one.robot.segments == (SegmentParams(d=0.012),) and one.robot.n_segments == 1
    assert one.field.psp == FieldParams().psp == (1.0, 2.0 / 3.0, 1.0 / 3.0)


def test_sizes_follow_n_and_m(tmp_path):
    text = _two(
        "[estimator]\n"
        f"Q = {_toml_matrix(6, 1e-10)}\nP0 = {_toml_matrix(6, 1e-4)}\nR = {_toml_matrix(3, 1e-8)}\n"
        "x0 = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]\n"
        "[sensor]\npoints = [2.0]\n"
    )
    sc = load_scenario(_write(tmp_path, text))
    assert sc.estimator.Q == _diag(6, 1e-10) and sc.estimator.P0 == _diag(6, 1e-4)
    assert sc.estimator.R == _diag(3, 1e-8) and sc.estimator.x0 == (0.1,) * 6
    both = load_scenario(_write(tmp_path, _two(f"[estimator]\nR = {_toml_matrix(6, 1e-8)}\n"), "m2.toml"))
    assert both.estimator.R == _diag(6, 1e-8)  # M = N = 2 by default
    tip_and_mid = load_scenario(
        _write(tmp_path, f"[sensor]\npoints = [0.5, 1.0]\n[estimator]\nR = {_toml_matrix(6, 1e-8)}\n", "m.toml")
    )
    assert tip_and_mid.sensor.points == (0.5, 1.0) and tip_and_mid.estimator.R == _diag(6, 1e-8)


def test_sensor_points_at_the_ends_of_the_range(tmp_path):
    sc = load_scenario(_write(tmp_path, _two("[sensor]\npoints = [0, 2, 1.5]\n")))
    assert sc.sensor.points == (0.0, 2.0, 1.5)
    assert all(isinstance(x, float) for x in sc.sensor.points)


def test_at_most_eight_segments(tmp_path):
    sc = load_scenario(_write(tmp_path, "[[robot.segments]]\n" * 8))
    assert sc.robot.n_segments == 8 and sc.field.psp == default_psp(8)


# ---------------------------------------------------------------------------
# files that do not: (file text, dotted key, pattern of the problem)

NINE = "[[robot.segments]]\n" * 9
BAD = [
    ("[robot]\nd = 0.01\n[[robot.segments]]\n", "robot.d", r"cannot be given together with \[\[robot.segments\]\]"),
    ("[robot]\nq0 = [0.1, 0.1, 0.1]\n[[robot.segments]]\n", "robot.q0", r"together with \[\[robot.segments\]\]"),
    ("[robot]\nq_min = 0.07\n[[robot.segments]]\n", "robot.q_min", r"together with"),
    ("[robot]\nq_max = 0.13\n[[robot.segments]]\n", "robot.q_max", r"together with"),
    ("[robot]\nsegments = []\n", "robot.segments", r"must have 1 to 8 \[\[robot.segments\]\] blocks; got 0$"),
    (NINE, "robot.segments", r"must have 1 to 8 \[\[robot.segments\]\] blocks; got 9$"),
    ("[robot.segments]\nd = 0.01\n", "robot.segments", r"must be an array of tables .*; got a table$"),
    ("[robot]\nsegments = 3\n", "robot.segments", r"must be an array of tables .*; got an integer$"),
    (
        "[robot]\nsegments = [1, 2]\n",
        "robot.segments",
        r"must be an array of tables .*; got an array holding an integer$",
    ),
    ("[robot]\nsegmnts = [1, 2]\n", "robot.segmnts", r"unknown key; did you mean 'segments'"),
    ("[[robot.segments]]\nqmax = 0.1\n", r"robot.segments\[0\].qmax", r"unknown key; did you mean 'q_max'"),
    ("[[robot.segments]]\nradius = 0.01\n", r"robot.segments\[0\].radius", r"unknown key; valid keys: d, q0"),
    ("[[robot.segments]]\nd = 0\n", r"robot.segments\[0\].d", r"must be in \[0.0001, 0.5\] m; got 0.0$"),
    ("[[robot.segments]]\nd = 1e-4\n", r"robot.segments\[0\].d", r"allow a bend of .* at most 6.283 rad"),
    ("[[robot.segments]]\nq0 = [0.1, 0.1]\n", r"robot.segments\[0\].q0", r"must have 3 numbers.*got 2$"),
    ("[[robot.segments]]\nq0 = [0.1, 0.1, 0.13]\n", r"robot.segments\[0\].q0", r"q0\[2\] = 0.13 is outside"),
    (_two("q_max = 0.095\n"), r"robot.segments\[1\].q_max", r"q0\[0\] = 0.1 is outside \[q_min, q_max\]"),
    (_two("q_min = 0.12\nq_max = 0.1\n"), r"robot.segments\[1\].q_min", r"q_min must be < q_max"),
    ("[[robot.segments]]\nq0 = [0.1, nan, 0.1]\n", r"robot.segments\[0\].q0\[1\]", r"must be a finite number"),
    (_two("[sensor]\npoints = [2.5]\n"), r"sensor.points\[0\]", r"must be in \[0, 2\]; got 2.5$"),
    (_two("[sensor]\npoints = [1.0, -0.1]\n"), r"sensor.points\[1\]", r"must be in \[0, 2\]; got -0.1$"),
    ("[sensor]\npoints = [1.5]\n", r"sensor.points\[0\]", r"must be in \[0, 1\]; got 1.5$"),
    (_two("[sensor]\npoints = [1.0, 2.0, 1.0]\n"), r"sensor.points\[2\]", r"1.0 repeats sensor.points\[0\]"),
    ("[sensor]\npoints = []\n", "sensor.points", r"must be a non-empty array of at most 16 xi in \[0, 1\]; got 0"),
    ("[sensor]\npoints = 1.0\n", "sensor.points", r"must be a non-empty array .*\(a float\)$"),
    ("[sensor]\npoints = [true]\n", r"sensor.points\[0\]", r"must be a number; got True \(a boolean\)$"),
    ("[sensor]\npoints = [0.1, nan]\n", r"sensor.points\[1\]", r"must be a finite number"),
    (_two("[field]\npsp = [2.5]\n"), r"field.psp\[0\]", r"must be in \(0, 2\]; got 2.5$"),
    (_two("[field]\npsp = [1.0, 0.0]\n"), r"field.psp\[1\]", r"must be in \(0, 2\]; got 0.0$"),
    (_two("[estimator]\nx0 = [0.1, 0.1, 0.1]\n"), "estimator.x0", r"must have 6 numbers \[l1, ..., l6\] \(m\); got 3$"),
    (_two('[estimator]\nx0 = "zero"\n'), "estimator.x0", r'must be "random" or 6 tendon lengths \[l1, ..., l6\]'),
    (
        _two(f"[estimator]\nQ = {_toml_matrix(3, 1e-10)}\n"),
        "estimator.Q",
        r"must be a number \(times I\) or a 6x6 array of numbers; got rows of lengths 3, 3, 3$",
    ),
    (_two(f"[estimator]\nP0 = {_toml_matrix(3, 1e-4)}\n"), "estimator.P0", r"or a 6x6 array of numbers"),
    (_two(f"[estimator]\nR = {_toml_matrix(3, 1e-8)}\n"), "estimator.R", r"or a 6x6 array"),  # M = N = 2
    (_two(f"[sensor]\npoints = [2.0]\n[estimator]\nR = {_toml_matrix(6, 1e-8)}\n"), "estimator.R", r"or a 3x3 array"),
    (f"[sensor]\npoints = [0.5, 1.0]\n[estimator]\nR = {_toml_matrix(3, 1e-8)}\n", "estimator.R", r"or a 6x6 array"),
    (f"[estimator]\nQ = {_toml_matrix(6, 1e-10)}\n", "estimator.Q", r"or a 3x3 array"),  # one segment, as today
]


@pytest.mark.parametrize("text,key,problem", BAD, ids=[f"{i}:{b[1]}" for i, b in enumerate(BAD)])
def test_bad_segment_input_is_named(tmp_path, text, key, problem):
    path = _write(tmp_path, text, "bad.toml")
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}: {key}: .*{problem}") as info:
        load_scenario(path)
    assert "\n" not in str(info.value)
    assert re.fullmatch(key, info.value.key)


@pytest.mark.parametrize("text,key,problem", BAD[::5], ids=[b[1] for b in BAD[::5]])
def test_bad_segment_input_through_the_cli(tmp_path, text, key, problem):
    path = _write(tmp_path, text, "bad.toml")
    out, err = io.StringIO(), io.StringIO()
    status = main(["run", str(path), "--json"], stdout=out, stderr=err)
    assert status == 2
    assert out.getvalue() == ""
    lines = err.getvalue().splitlines()
    assert len(lines) == 1
    assert re.match(rf"continuum-sim: error: {re.escape(str(path))}: {key}: .*{problem}", lines[0])


# ---------------------------------------------------------------------------
# round trips


def _round_trip(sc: Scenario) -> Scenario:
    return parse_scenario(tomllib.loads(scenarios.dump_scenario(sc)), "dumped")


def test_dump_round_trip_one_two_three_segments():
    one = Scenario(name="one", robot=RobotParams(segments=(SegmentParams(d=0.012, q0=(0.09, 0.1, 0.11)),)))
    two = Scenario(
        name="two",
        robot=RobotParams(radius=0.01, segments=(SHORT, SHORT)),
        estimator=EstimatorParams(Q=_diag(6, 2e-10), P0=_diag(6, 1e-4), R=_diag(3, 1e-8), x0=(0.05,) * 6),
        sensor=SensorParams(sigma=2e-4, points=(2.0,)),
        field=FieldParams(psp=(2.0, 1.5, 1.0, 0.5)),
    )
    three = Scenario(
        name="three",
        robot=RobotParams(segments=(SegmentParams(), SHORT, SegmentParams(d=0.01, q_min=0.09, q_max=0.11))),
        estimator=EstimatorParams(R=_diag(9, 1e-8)),
        sensor=SensorParams(points=(1.0, 2.0, 3.0)),
        field=FieldParams(psp=default_psp(3)),
        target=TargetSpec(position=(0.0, 0.05, 0.2)),
        obstacles=(ObstacleSpec(position=(0.05, 0.0, 0.15), velocity=(-0.01, 0.0, 0.0)),),
    )
    for sc in (one, two, three):
        text = scenarios.dump_scenario(sc)
        assert text.count("[[robot.segments]]") == sc.robot.n_segments
        assert _round_trip(sc) == sc
    # a one-segment file without segments writes neither new key
    text = scenarios.dump_scenario(Scenario())
    assert "segments" not in text and "points" not in text
    assert _round_trip(Scenario()) == Scenario()


def test_the_issues_example_round_trips(tmp_path):
    sc = load_scenario(_write(tmp_path, TWO_SEGMENTS))
    assert _round_trip(sc) == sc and sc.name == "seg"


_SEGMENTS = st.builds(
    SegmentParams,
    d=st.sampled_from([0.01, 0.0134, 0.02]),
    q0=st.tuples(*[st.floats(0.09, 0.11)] * 3),
    q_min=st.floats(0.07, 0.085),
    q_max=st.floats(0.115, 0.13),
)


@settings(max_examples=40, deadline=None)
@given(data=st.data(), segments=st.lists(_SEGMENTS, min_size=1, max_size=4))
def test_any_valid_arm_round_trips(data, segments):
    n = len(segments)
    points = data.draw(st.none() | st.lists(st.floats(0.0, n), min_size=1, max_size=4, unique=True).map(tuple))
    m = n if points is None else len(points)
    r_value = data.draw(st.sampled_from([1e-8, _diag(3 * m, 1e-8)]))
    q_value = data.draw(st.sampled_from([1e-10, _diag(3 * n, 1e-10)]))
    sc = Scenario(
        robot=RobotParams(segments=tuple(segments)),
        sensor=SensorParams(points=points),
        estimator=EstimatorParams(Q=q_value, R=r_value),
        field=FieldParams(psp=default_psp(n)),
    )
    assert validation.check_scenario(sc) == sc
    assert _round_trip(sc) == sc


# ---------------------------------------------------------------------------
# today's files


def _as_records(doc) -> Scenario:
    """A single-segment document built straight into the records (arrays as
    tuples), without the parser: what a file meant before segments existed."""

    def tuples(v):
        return tuple(tuples(x) for x in v) if isinstance(v, list) else v

    def record(cls, table):
        return cls(**{k: tuples(v) for k, v in table.items()})

    values = {k: doc[k] for k in ("name", "description", "duration", "dt", "seed", "planner") if k in doc}
    for name, cls in (
        ("robot", RobotParams),
        ("estimator", EstimatorParams),
        ("sensor", SensorParams),
        ("field", FieldParams),
        ("safety", SafetyParams),
    ):
        if name in doc:
            values[name] = record(cls, doc[name])
    if "target" in doc:
        target = doc["target"]
        circle = record(CircleTarget, target["circle"]) if "circle" in target else None
        values["target"] = TargetSpec(position=tuples(target.get("position")), circle=circle)
    values["obstacles"] = tuple(record(ObstacleSpec, o) for o in doc.get("obstacles", []))
    return Scenario(**values)


@pytest.mark.parametrize("name", scenarios.PAPER_SCENARIOS)
def test_todays_builtins_mean_what_they_meant(name):
    sc = load_scenario(name)
    doc = tomllib.loads(scenarios.builtin_path(name).read_text())
    assert sc == _as_records(dict(doc, name=name))
    assert sc.robot.segments == () and sc.robot.n_segments == 1 and sc.sensor.points is None
    assert sensor_points(sc) == (1.0,) and sc.field.psp == (1.0, 2.0 / 3.0, 1.0 / 3.0)
    text = scenarios.dump_scenario(sc)
    assert "segments" not in text and "points" not in text
    assert parse_scenario(tomllib.loads(text), "dumped") == sc


def test_describe_overrides_and_the_paper_preset_with_segments(tmp_path):
    sc = load_scenario(_write(tmp_path, TWO_SEGMENTS))
    assert scenarios.with_overrides(sc, "seg", seed=3, duration=2.0) == dataclasses.replace(sc, seed=3, duration=2.0)
    paper = scenarios.paper_preset(sc)
    assert paper.robot == sc.robot and paper.sensor == sc.sensor and paper.field.psp == sc.field.psp
    assert validation.check_scenario(paper) == paper
    assert scenarios.describe("circle").startswith("Fig. 6")


# ---------------------------------------------------------------------------
# the library: check_value / check_changes / check_scenario with a context

TWO = Scenario(robot=RobotParams(segments=(SHORT, SHORT)), field=FieldParams(psp=default_psp(2)))


def test_live_changes_are_sized_by_the_scenario():
    field = validation.check_changes("field", TWO.field, {"psp": [2.0, 1.5]}, TWO)
    assert field.psp == (2.0, 1.5)
    with pytest.raises(ParameterError, match=r"^field.psp\[0\]: must be in \(0, 1\]; got 2.0$"):
        validation.check_changes("field", TWO.field, {"psp": [2.0, 1.5]})  # no context: one segment
    with pytest.raises(ParameterError, match=r"^field.psp\[0\]: must be in \(0, 2\]; got 2.5$"):
        validation.check_changes("field", TWO.field, {"psp": [2.5]}, TWO)
    estimator = validation.check_changes("estimator", TWO.estimator, {"Q": _diag(6, 1e-10), "x0": [0.05] * 6}, TWO)
    assert estimator.Q == _diag(6, 1e-10) and estimator.x0 == (0.05,) * 6
    with pytest.raises(ParameterError, match=r"^estimator.R: must be a number \(times I\) or a 6x6 array of numbers"):
        validation.check_changes("estimator", TWO.estimator, {"R": _diag(3, 1e-8)}, TWO)
    with pytest.raises(ParameterError, match=r"^estimator.P0: must be a number \(times I\) or a 6x6 array"):
        validation.check_changes("estimator", TWO.estimator, {"P0": _diag(9, 1e-4)}, TWO)
    with pytest.raises(ParameterError, match=r"^estimator.x0: must have 6 numbers \[l1, ..., l6\] \(m\); got 3$"):
        validation.check_changes("estimator", TWO.estimator, {"x0": (0.05,) * 3}, TWO)
    sensor = validation.check_changes("sensor", TWO.sensor, {"points": (0.0, 2.0)}, TWO)
    assert sensor.points == (0.0, 2.0)
    with pytest.raises(ParameterError, match=r"^sensor.points\[0\]: must be in \[0, 2\]; got 3.0$"):
        validation.check_changes("sensor", TWO.sensor, {"points": (3.0,)}, TWO)
    assert TWO.field.psp == default_psp(2) and TWO.sensor.points is None  # nothing changed


def test_a_change_of_m_or_n_must_fit_the_rest_of_the_scenario():
    with_r = dataclasses.replace(TWO, estimator=EstimatorParams(R=_diag(6, 1e-8)))
    with pytest.raises(
        ParameterError,
        match=r"^sensor.points: estimator.R no longer fits: must be a number \(times I\) or a 3x3 array of numbers",
    ):
        validation.check_changes("sensor", with_r.sensor, {"points": (2.0,)}, with_r)
    assert validation.check_changes("sensor", TWO.sensor, {"points": (2.0,)}, TWO).points == (2.0,)  # R scalar
    with_x0 = dataclasses.replace(TWO, estimator=EstimatorParams(x0=(0.05,) * 6))
    three = (SHORT, SHORT, SHORT)
    with pytest.raises(ParameterError, match=r"^robot.segments: estimator.x0 no longer fits: must have 9 numbers"):
        validation.check_changes("robot", with_x0.robot, {"segments": three}, with_x0)
    with pytest.raises(ParameterError, match=r"^robot.segments: field.psp\[0\] no longer fits: must be in \(0, 1\]"):
        validation.check_changes("robot", TWO.robot, {"segments": (SHORT,)}, TWO)
    tracked = dataclasses.replace(TWO, sensor=SensorParams(points=(2.0,)), field=FieldParams())
    with pytest.raises(
        ParameterError, match=r"^robot.segments: sensor.points\[0\] no longer fits: must be in \[0, 1\]"
    ):
        validation.check_changes("robot", tracked.robot, {"segments": (SHORT,)}, tracked)
    robot = validation.check_changes("robot", TWO.robot, {"segments": list(three)}, TWO)
    assert robot.segments == three and robot.n_segments == 3


def test_check_scenario_with_segments():
    assert validation.check_scenario(TWO) == TWO
    as_list = dataclasses.replace(TWO, robot=RobotParams(segments=[SHORT, SHORT]))  # type: ignore[arg-type]
    assert validation.check_scenario(as_list) == TWO  # normal form: tuples
    bad_q0 = dataclasses.replace(SHORT, q0=(0.05, 0.07, 0.05))
    with pytest.raises(ParameterError, match=r"^robot.segments\[1\].q0: q0\[1\] = 0.07 is outside \[q_min, q_max\]"):
        validation.check_scenario(dataclasses.replace(TWO, robot=RobotParams(segments=(SHORT, bad_q0))))
    with pytest.raises(ParameterError, match=r"^robot.segments\[0\]: must be a SegmentParams; got 3 \(an integer\)$"):
        validation.check_scenario(dataclasses.replace(TWO, robot=RobotParams(segments=(3,))))  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"^robot.segments: at most 8 segments are allowed; got 9$"):
        validation.check_scenario(dataclasses.replace(TWO, robot=RobotParams(segments=(SHORT,) * 9)))
    with pytest.raises(ParameterError, match=r"^sensor.points\[1\]: 1.0 repeats sensor.points\[0\]"):
        validation.check_scenario(dataclasses.replace(TWO, sensor=SensorParams(points=(1.0, 1.0))))
    with pytest.raises(ParameterError, match=r"^estimator.R: must be a number \(times I\) or a 3x3 array"):
        validation.check_scenario(
            dataclasses.replace(TWO, sensor=SensorParams(points=(2.0,)), estimator=EstimatorParams(R=_diag(6, 1e-8)))
        )
    with pytest.raises(ParameterError, match=r"^sensor.points\[0\]: must be in \[0, 1\]; got 2.0$"):
        validation.check_scenario(Scenario(sensor=SensorParams(points=(2.0,))))


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 8), xs=st.lists(st.floats(-1.0, 9.0), min_size=1, max_size=6, unique=True))
def test_sensor_points_are_accepted_exactly_inside_zero_to_n(n, xs):
    inside = all(0.0 <= x <= n for x in xs)
    if inside:
        assert validation.check_value("sensor.points", xs, Sizes(segments=n)) == tuple(xs)
    else:
        with pytest.raises(ParameterError, match=rf"^sensor.points\[\d\]: must be in \[0, {n}\]; got "):
            validation.check_value("sensor.points", xs, Sizes(segments=n))


def test_rule_text_says_the_sizes_of_its_context():
    assert validation.rule_text("field.psp") == "1 to 32 numbers xi, each in (0, 1] (1 = tip)"
    assert validation.rule_text("field.psp", Sizes(segments=3)) == "1 to 32 numbers xi, each in (0, 3] (3 = tip)"
    assert validation.rule_text("estimator.Q", TWO).startswith("a number (times I) or a 6x6 symmetric")
    assert validation.rule_text("estimator.R", Sizes(segments=2, points=1)).startswith("a number (times I) or a 3x3")
    assert validation.rule_text("estimator.x0", TWO).startswith('"random" or 6 tendon lengths [l1, ..., l6]')
    assert validation.rule_text("sensor.points", TWO).startswith("1 to 16 distinct numbers xi, each in [0, 2]")
    assert validation.rule_text("robot.segments").startswith("0 to 8 segments")
    assert validation.rule_text("robot.segments[2].d") == validation.rule_text("robot.d")


# ---------------------------------------------------------------------------
# every value of a full three-segment file, made extreme or of the wrong kind

_THREE = Scenario(
    name="three",
    robot=RobotParams(segments=(SegmentParams(), SHORT, SegmentParams(d=0.01, q_min=0.09, q_max=0.11))),
    estimator=EstimatorParams(Q=_diag(9, 1e-10), R=_diag(6, 1e-8), P0=1e-4, x0=(0.1,) * 3 + (0.05,) * 3 + (0.1,) * 3),
    sensor=SensorParams(points=(1.5, 3.0)),
    field=FieldParams(psp=default_psp(3)),
)


def _numeric_leaves(value, path=()):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _numeric_leaves(v, path + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _numeric_leaves(v, path + (i,))
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield path


def _dotted(path) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


_DOC = tomllib.loads(scenarios.dump_scenario(_THREE))
_SEGMENT_LEAVES = [
    p for p in _numeric_leaves(_DOC) if p[0] in ("robot", "estimator", "sensor", "field") and p != ("sensor", "dropout")
]


def test_the_three_segment_document_is_complete():
    assert parse_scenario(_DOC, "three.toml") == _THREE
    keys = {_dotted(p) for p in _SEGMENT_LEAVES}
    assert {"robot.segments[2].q0[1]", "estimator.Q[8][8]", "estimator.R[5][0]", "sensor.points[1]"} <= keys
    assert {"field.psp[8]", "estimator.x0[8]"} <= keys


@pytest.mark.parametrize("bad", [1e300, 5e-324, float("nan"), -1.0, 10.0, "x", True])
def test_every_value_of_a_three_segment_file_is_checked(bad):
    """Each numeric value replaced by ``bad``: the file loads into a valid
    scenario or is refused with one line naming that value's key (or its
    record's cross-field rule, which names a key of the same record)."""
    refused = 0
    for path in _SEGMENT_LEAVES:
        doc = copy.deepcopy(_DOC)
        parent = doc
        for part in path[:-1]:
            parent = parent[part]
        parent[path[-1]] = bad
        key = _dotted(path)
        try:
            sc = parse_scenario(doc, "three.toml")
        except ScenarioError as exc:
            refused += 1
            text = str(exc)
            assert "\n" not in text and text.startswith("three.toml: "), text
            record = re.sub(r"\.[a-z_0-9]+(\[\d+\])*$", "", re.sub(r"(\[\d+\])+$", "", key))
            assert exc.key is not None and (key.startswith(exc.key) or exc.key.startswith(record)), (key, text)
            continue
        assert validation.check_scenario(sc) == sc
    assert refused >= len(_SEGMENT_LEAVES) // 3  # most of these values are out of range somewhere
