"""The rule of every scenario parameter, in one place.

Scenario files (:func:`continuum.scenarios.parse_scenario`) and the live
changes of a running :class:`~continuum.simulation.Simulation` (``set_*``,
``add_obstacle``, ``reset``) check their values here, so a value is accepted
or refused the same way wherever it comes from. A refused value raises
:class:`ParameterError` (a ValueError) with a one-line text
``<key>: <problem>``, the key dotted as in a scenario file (``field.eta``,
``obstacles[2].position[0]``); the loader adds the file name in front.

The ranges are those of a tendon-driven arm of some centimetres to a few
metres (SI units): values outside them are legal numbers that cannot be
simulated (an overflowing variance, a period shorter than a tick) or give
nonsense (a 1e300 m obstacle). :data:`RULES` lists them; :func:`rule_text`
says one in words.

Public functions: :func:`check_value` (one value by its key),
:func:`check_changes` (several fields of one record, with the record's
cross-field rules), :func:`check_record` (a whole record),
:func:`check_scenario` (a whole Scenario), :func:`check_seed`,
:func:`check_index`.

Sizes that depend on the arm: an arm of N segments has 3N tendon lengths, so
``estimator.x0`` has 3N entries, ``estimator.Q`` and ``estimator.P0`` are
3N x 3N, ``field.psp`` lies in (0, N] and ``sensor.points`` in [0, N]; M
trackers measure 3M coordinates, so ``estimator.R`` is 3M x 3M. The checks
of a value take a ``context`` saying N and M: a :class:`Sizes`, or the
:class:`~continuum.params.Scenario` the value is meant for (a live change
passes the running scenario); without one N = M = 1, a single segment
tracked at its tip. A change of ``robot.segments`` or ``sensor.points``
checked with a Scenario as context also re-checks the values whose sizes
follow from it (see :func:`check_changes`).
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Dict, Mapping, Optional, Set, Tuple, Union

import numpy as np

from .params import (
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
    sensor_points,
)

__all__ = [
    "ParameterError",
    "Rule",
    "RULES",
    "COVARIANCE_RANGE",
    "MAX_STEPS",
    "MAX_OBSTACLES",
    "MAX_WAYPOINTS",
    "MAX_SEED",
    "POSITION_LIMIT",
    "MAX_BEND",
    "MAX_SEGMENTS",
    "MAX_SENSOR_POINTS",
    "Sizes",
    "Context",
    "sizes_of",
    "sized",
    "rule_for",
    "rule_text",
    "check_value",
    "check_changes",
    "check_record",
    "check_scenario",
    "check_seed",
    "check_count",
    "check_index",
    "check_run_length",
]

#: Covariance eigenvalues allowed, m^2: a std from 1e-12 m to 1 m. Beyond them
#: the filter's arithmetic overflows or underflows (P0 = 1e300 overflows the
#: inverse of the innovation covariance).
COVARIANCE_RANGE = (1e-24, 1.0)
#: Longest run, in ticks (duration / dt).
MAX_STEPS = 10_000_000
#: Most obstacles a scenario or a running simulation may hold (the safe
#: planner's work grows with their number).
MAX_OBSTACLES = 64
#: Most rows of an obstacle's waypoints.
MAX_WAYPOINTS = 10_000
#: Seeds are 0 <= seed < MAX_SEED (a 63-bit integer).
MAX_SEED = 2**63
#: Every coordinate of a position (target, obstacle, circle centre) lies in
#: [-POSITION_LIMIT, POSITION_LIMIT] m: a few metres around the base.
POSITION_LIMIT = 5.0
#: Largest bend (rad) the length limits may allow a segment: one full turn.
MAX_BEND = 2.0 * math.pi
#: Most segments an arm may have (``[[robot.segments]]`` blocks).
MAX_SEGMENTS = 8
#: Most trackers (entries of ``sensor.points``).
MAX_SENSOR_POINTS = 16


class ParameterError(ValueError):
    """A refused parameter value. ``str()`` is ``<key>: <problem>``; the
    attributes ``key`` (dotted) and ``problem`` keep the parts apart."""

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{key}: {self.problem}")


@dataclass(frozen=True)
class Sizes:
    """What the size-dependent rules depend on: ``segments`` (N) and
    ``points`` (M, the number of trackers). The default is one segment
    tracked at its tip."""

    segments: int = 1
    points: int = 1


#: What a check's ``context`` may be: the Scenario a value is meant for, its
#: Sizes, or None (one segment, one tracker).
Context = Union[Scenario, Sizes, None]


def sizes_of(context: Context) -> Sizes:
    """N and M of ``context``: a Scenario's ``robot.n_segments`` and
    ``len(sensor_points(scenario))``; a Sizes itself; None gives Sizes()."""
    if context is None:
        return Sizes()
    if isinstance(context, Sizes):
        return context
    if isinstance(context, Scenario):
        return Sizes(segments=context.robot.n_segments, points=len(sensor_points(context)))
    raise ParameterError("context", f"must be a Scenario, a Sizes or None; got {show(context)} ({kind_of(context)})")


@dataclass(frozen=True)
class Rule:
    """The rule of one parameter.

    ``kind``: ``real`` (a finite number in the interval), ``integer``,
    ``bool``, ``string`` (at most ``hi`` characters), ``choice`` (one of
    ``choices``), ``planner`` (one of the registered
    ``continuum.planning.names()``, read when checked), ``vector`` (``size`` reals, each in the interval),
    ``covariance`` (a number times I or a ``size`` x ``size`` symmetric
    positive definite array, eigenvalues in the interval), ``psp`` (1 to
    ``size`` reals in the interval), ``points`` (None, or 1 to ``size``
    distinct reals in the interval), ``segments`` (0 to ``size``
    SegmentParams), ``waypoints`` (1 to ``size`` rows [t, x, y, z], t in the
    interval and strictly increasing, positions as ``position``), ``x0``
    (``"random"`` or a vector of ``size`` tendon lengths), ``circle``
    (non-zero real in the interval).

    ``scale``: ``""`` (fixed), ``"segments"`` or ``"points"``: the rule as
    written is for N = 1 (M = 1) and grows with the context's count: the
    ``size`` of ``covariance`` and ``x0`` and the ``hi`` of ``psp`` and
    ``points`` are multiplied by it (see :func:`sized`).
    """

    kind: str
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    unit: str = ""
    size: int = 3
    choices: Tuple[str, ...] = ()
    what: str = ""
    """How a vector's entries are named in messages, e.g. ``[x, y, z]``."""
    scale: str = ""
    """``""``, ``"segments"`` (grows with N) or ``"points"`` (grows with M)."""


_LENGTH = Rule("real", 0.0, 5.0, lo_open=True, unit="m")  # a tendon length
_POSITION = Rule("vector", -POSITION_LIMIT, POSITION_LIMIT, unit="m", what="[x, y, z]")
_VELOCITY = Rule("vector", -5.0, 5.0, unit="m/s", what="[vx, vy, vz]")
_TENDONS = Rule("vector", 0.0, 5.0, lo_open=True, unit="m", what="[l1, l2, l3]")
_COV = Rule("covariance", *COVARIANCE_RANGE, unit="m^2", scale="segments")

#: Every parameter of a scenario, by its dotted key (obstacles as
#: ``obstacles.<field>``). Unlisted SafetyParams fields (a planner's new
#: setting) take :data:`_SAFETY_DEFAULT_RULE` or ``bool``, by their default.
RULES: Mapping[str, Rule] = {
    "name": Rule("string", hi=200),
    "description": Rule("string", hi=10_000),
    "duration": Rule("real", 0.0, 1e6, lo_open=True, unit="s"),
    "dt": Rule("real", 1e-5, 1.0, unit="s"),
    "seed": Rule("integer", 0, MAX_SEED - 1),
    "planner": Rule("planner"),
    "robot.d": Rule("real", 1e-4, 0.5, unit="m"),
    "robot.radius": Rule("real", 0.0, 0.5, unit="m"),
    "robot.q0": _TENDONS,
    "robot.q_min": _LENGTH,
    "robot.q_max": _LENGTH,
    # 1 um/s floor: a subnormal limit overflows the QP's scaling u / speed_max
    "robot.speed_max": Rule("real", 1e-6, 10.0, unit="m/s"),
    "robot.process_sigma": Rule("real", 0.0, 0.01, unit="m"),
    "robot.segments": Rule("segments", size=MAX_SEGMENTS),
    "robot.segments.d": Rule("real", 1e-4, 0.5, unit="m"),
    "robot.segments.q0": _TENDONS,
    "robot.segments.q_min": _LENGTH,
    "robot.segments.q_max": _LENGTH,
    "estimator.Q": _COV,
    "estimator.R": dataclasses.replace(_COV, scale="points"),
    "estimator.P0": _COV,
    "estimator.x0": Rule("x0", 0.0, 5.0, lo_open=True, unit="m", what="[l1, l2, l3]", scale="segments"),
    "estimator.iterations": Rule("integer", 1, 100),
    "sensor.sigma": Rule("real", 0.0, 0.1, unit="m"),
    "sensor.dropout": Rule("real", 0.0, 1.0),
    "sensor.points": Rule("points", 0.0, 1.0, size=MAX_SENSOR_POINTS, scale="segments"),
    "field.c": Rule("real", 0.0, 100.0, lo_open=True, unit="1/s"),
    "field.eta": Rule("real", 0.0, 1e-3, unit="m^4/s"),
    "field.rho0": Rule("real", 0.0, 1.0, lo_open=True, unit="m"),
    "field.psp": Rule("psp", 0.0, 1.0, lo_open=True, size=32, scale="segments"),
    "safety.alpha": Rule("real", 0.0, 1000.0, unit="1/s"),
    "safety.margin": Rule("real", 0.0, 0.1, unit="m"),
    "safety.activation": Rule("real", 0.0, 1.0, unit="m"),
    "safety.damping": Rule("real", 0.0, 1.0),
    "safety.sigma_gate": Rule("real", 0.0, 1.0, unit="m"),
    "safety.uncertainty_k": Rule("real", 0.0, 10.0),
    "safety.lookahead": Rule("real", 0.0, 60.0, unit="s"),
    "safety.hull_stretch": Rule("real", 0.0, 10.0),
    "safety.hull_lateral": Rule("bool"),
    "target.position": _POSITION,
    "target.circle.center": _POSITION,
    "target.circle.radius": Rule("real", 0.0, POSITION_LIMIT, unit="m"),
    "target.circle.period": Rule("circle", -1e6, 1e6, unit="s"),
    "obstacles.radius": Rule("real", 0.0, 1.0, unit="m"),
    "obstacles.position": _POSITION,
    "obstacles.velocity": _VELOCITY,
    "obstacles.waypoints": Rule("waypoints", -1e7, 1e7, unit="s", size=MAX_WAYPOINTS),
}
_SAFETY_DEFAULT_RULE = Rule("real", 0.0, 1e6)

#: The record class of each table, for :func:`check_record` / :func:`check_changes`.
_RECORDS: Dict[str, type] = {
    "robot": RobotParams,
    "robot.segments": SegmentParams,
    "estimator": EstimatorParams,
    "sensor": SensorParams,
    "field": FieldParams,
    "safety": SafetyParams,
    "target.circle": CircleTarget,
    "obstacles": ObstacleSpec,
}


# --------------------------------------------------------------------------
# describing values and rules


def kind_of(value) -> str:
    """What a value is, for messages (bool before int: bool is an int in Python)."""
    if isinstance(value, (bool, np.bool_)):
        return "a boolean"
    if isinstance(value, (int, np.integer)):
        return "an integer"
    if isinstance(value, (float, np.floating)):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "an array"
    if isinstance(value, Mapping):
        return "a table"
    if value is None:
        return "nothing"
    return f"a {type(value).__name__}"


def show(value) -> str:
    """A short repr (an integer too long to print is described by its size)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**30:
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    try:
        text = repr(value)
    except Exception:  # a repr that fails is described by its type
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= 60 else text[:57] + "..."


def _num(x: float) -> str:
    return f"{x:g}"


def _interval(rule: Rule) -> str:
    lo = "(" if rule.lo_open else "["
    return f"{lo}{_num(rule.lo)}, {_num(rule.hi)}]"


def rule_text(key: str, context: Context = None) -> str:
    """One line saying what ``key`` accepts (for tooltips and messages);
    sizes for the N and M of ``context`` (see :func:`sizes_of`)."""
    rule = sized(rule_for(key), sizes_of(context))
    unit = f" {rule.unit}" if rule.unit else ""
    if rule.kind == "real":
        return f"a number in {_interval(rule)}{unit}"
    if rule.kind == "integer":
        return f"an integer in [{rule.lo}, {rule.hi}]"
    if rule.kind == "bool":
        return "true or false"
    if rule.kind == "string":
        return f"a string of at most {rule.hi} characters"
    if rule.kind in ("choice", "planner"):
        return "one of " + ", ".join(_choices(rule))
    if rule.kind == "vector":
        return f"{rule.size} numbers {rule.what}, each in {_interval(rule)}{unit}"
    if rule.kind == "covariance":
        n = rule.size
        return (
            f"a number (times I) or a {n}x{n} symmetric positive definite array, eigenvalues in {_interval(rule)}{unit}"
        )
    if rule.kind == "psp":
        return f"1 to {rule.size} numbers xi, each in {_interval(rule)} ({_num(rule.hi)} = tip)"
    if rule.kind == "points":
        return f"1 to {rule.size} distinct numbers xi, each in {_interval(rule)} (default: every segment's end)"
    if rule.kind == "segments":
        return f"0 to {rule.size} segments of d, q0, q_min, q_max, base first (none: one of the robot's own)"
    if rule.kind == "waypoints":
        return (
            f"1 to {rule.size} rows [t, x, y, z], t strictly increasing in {_interval(rule)} s, "
            "positions as obstacles.position"
        )
    if rule.kind == "x0":
        return f'"random" or {rule.size} tendon lengths {rule.what}, each in {_interval(rule)}{unit}'
    if rule.kind == "circle":
        return f"a non-zero number in {_interval(rule)}{unit}, at least dt in magnitude (negative turns clockwise)"
    raise AssertionError(rule.kind)


def _lengths_what(n: int) -> str:
    """How n tendon lengths are named in messages: ``[l1, l2, l3]``, ``[l1, ..., l6]``."""
    return "[l1, l2, l3]" if n == 3 else f"[l1, ..., l{n}]"


def sized(rule: Rule, sizes: Sizes) -> Rule:
    """``rule`` for an arm of ``sizes.segments`` segments and ``sizes.points``
    trackers: a scaled rule's ``size`` (covariance: 3 per count; x0: 3 per
    count) or ``hi`` (psp, points: 1 per count) grows with its count."""
    if not rule.scale:
        return rule
    count = sizes.segments if rule.scale == "segments" else sizes.points
    if rule.kind == "covariance":
        return dataclasses.replace(rule, size=3 * count)
    if rule.kind == "x0":
        return dataclasses.replace(rule, size=3 * count, what=_lengths_what(3 * count))
    return dataclasses.replace(rule, hi=rule.hi * count)


def rule_for(key: str) -> Rule:
    """The rule of a dotted key (``obstacles[3].radius`` -> ``obstacles.radius``)."""
    generic = re.sub(r"\[\d+\]", "", key)
    if generic in RULES:
        return RULES[generic]
    if generic.startswith("safety."):
        name = generic[len("safety.") :]
        fields = {f.name: f for f in dataclasses.fields(SafetyParams)}
        if name in fields:
            return Rule("bool") if isinstance(fields[name].default, bool) else _SAFETY_DEFAULT_RULE
    raise ParameterError(key, "unknown parameter")


# --------------------------------------------------------------------------
# one value


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _real(key: str, value, rule: Rule) -> float:
    """A finite number inside the rule's interval, as a float."""
    unit = f" ({rule.unit})" if rule.unit else ""
    if not _is_number(value):
        raise ParameterError(key, f"must be a number{unit}; got {show(value)} ({kind_of(value)})")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise ParameterError(key, f"must be a finite number{unit}; got {show(value)}")
    too_low = x <= rule.lo if rule.lo_open else x < rule.lo
    if too_low or x > rule.hi:
        raise ParameterError(key, f"must be in {_interval(rule)}{' ' + rule.unit if rule.unit else ''}; got {x!r}")
    return x


def _integer(key: str, value, rule: Rule) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
        raise ParameterError(key, f"must be an integer; got {show(value)} ({kind_of(value)})")
    n = int(value)
    if not rule.lo <= n <= rule.hi:
        raise ParameterError(key, f"must be an integer in [{rule.lo}, {rule.hi}]; got {show(n)}")
    return n


def _sequence(key: str, value, what: str) -> list:
    """A list, tuple or 1-d array as a list (anything else is refused)."""
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise ParameterError(key, f"must be {what}; got an array of shape {value.shape}")
        return list(value)
    if not isinstance(value, (list, tuple)):
        raise ParameterError(key, f"must be {what}; got {show(value)} ({kind_of(value)})")
    return list(value)


def _vector(key: str, value, rule: Rule) -> Tuple[float, ...]:
    what = f"an array of {rule.size} numbers {rule.what} ({rule.unit})".replace(" ()", "")
    items = _sequence(key, value, what)
    if len(items) != rule.size:
        raise ParameterError(key, f"must have {rule.size} numbers {rule.what} ({rule.unit}); got {len(items)}")
    element = dataclasses.replace(rule, kind="real")
    return tuple(_real(f"{key}[{i}]", v, element) for i, v in enumerate(items))


def _covariance(key: str, value, rule: Rule):
    """A float (times I) or a tuple of n = ``rule.size`` tuples of n,
    symmetric positive definite, eigenvalues in the rule's interval."""
    n = rule.size
    what = f"a number (times I) or a {n}x{n} array of numbers"
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if _is_number(value):
        x = _real(key, value, Rule("real", -math.inf, math.inf))
        if not x > 0.0:
            raise ParameterError(key, f"must be positive definite (a number > 0 times I); got {x!r}")
        stored: Any = x
        matrix = x * np.eye(n)
    else:
        if isinstance(value, np.ndarray) and value.shape != (n, n):
            raise ParameterError(key, f"must be {what}; got an array of shape {value.shape}")
        rows = _sequence(key, list(value) if isinstance(value, np.ndarray) else value, what)
        if len(rows) != n or not all(isinstance(r, (list, tuple, np.ndarray)) and len(r) == n for r in rows):
            lists = all(isinstance(r, (list, tuple, np.ndarray)) for r in rows)
            shape = "rows of lengths " + ", ".join(str(len(r)) for r in rows) if lists else f"{len(rows)} entries"
            raise ParameterError(key, f"must be {what}; got {shape}")
        anything = Rule("real", -math.inf, math.inf)
        stored = tuple(
            tuple(_real(f"{key}[{i}][{j}]", v, anything) for j, v in enumerate(row)) for i, row in enumerate(rows)
        )
        matrix = np.array(stored)
        if not np.allclose(matrix, matrix.T, rtol=1e-9, atol=0.0):
            raise ParameterError(key, f"must be symmetric; got {show(stored)}")
    lo, hi = rule.lo, rule.hi
    biggest = float(np.max(np.abs(matrix)))
    if biggest > hi:  # before the eigenvalues, which could overflow
        raise ParameterError(
            key,
            f"eigenvalues must lie in [{_num(lo)}, {_num(hi)}] m^2 (a std from 1e-12 m to 1 m); "
            f"got an entry of {biggest:.3g}",
        )
    eig = np.linalg.eigvalsh(matrix)
    if not eig[0] > 0.0:
        raise ParameterError(key, f"must be positive definite; got {show(stored)} (smallest eigenvalue {eig[0]:.3g})")
    if eig[0] < lo or eig[-1] > hi:
        raise ParameterError(
            key,
            f"eigenvalues must lie in [{_num(lo)}, {_num(hi)}] m^2 (a std from 1e-12 m to 1 m); "
            f"got {eig[0]:.3g} .. {eig[-1]:.3g}",
        )
    return stored


def _psp(key: str, value, rule: Rule) -> Tuple[float, ...]:
    what = f"a non-empty array of at most {rule.size} xi in {_interval(rule)}"
    items = _sequence(key, value, what)
    if not 1 <= len(items) <= rule.size:
        raise ParameterError(key, f"must be {what}; got {len(items)} entries")
    element = dataclasses.replace(rule, kind="real")
    return tuple(_real(f"{key}[{i}]", x, element) for i, x in enumerate(items))


def _points(key: str, value, rule: Rule) -> Optional[Tuple[float, ...]]:
    """None (every segment's end), or 1 to ``rule.size`` distinct xi in the interval."""
    if value is None:
        return None
    what = f"a non-empty array of at most {rule.size} xi in {_interval(rule)}"
    items = _sequence(key, value, what)
    if not 1 <= len(items) <= rule.size:
        raise ParameterError(key, f"must be {what}; got {len(items)} entries")
    element = dataclasses.replace(rule, kind="real")
    points = tuple(_real(f"{key}[{i}]", x, element) for i, x in enumerate(items))
    for i, x in enumerate(points):
        first = points.index(x)
        if first < i:
            raise ParameterError(f"{key}[{i}]", f"{x!r} repeats {key}[{first}]; each tracker has its own xi")
    return points


def _segments(key: str, value, rule: Rule) -> Tuple[SegmentParams, ...]:
    """0 to ``rule.size`` SegmentParams, each checked as a record."""
    items = _sequence(key, value, f"an array of at most {rule.size} SegmentParams (base first)")
    if len(items) > rule.size:
        raise ParameterError(key, f"at most {rule.size} segments are allowed; got {len(items)}")
    return tuple(check_record(f"{key}[{i}]", segment) for i, segment in enumerate(items))


def _waypoints(key: str, value, rule: Rule):
    what = f"a non-empty array of at most {rule.size} rows [t, x, y, z]"
    if isinstance(value, np.ndarray):
        value = [list(r) for r in value] if value.ndim == 2 else value
    rows_in = _sequence(key, value, what)
    if not 1 <= len(rows_in) <= rule.size:
        raise ParameterError(key, f"must be {what}; got {len(rows_in)} rows")
    time = Rule("real", rule.lo, rule.hi, unit="s")
    rows = []
    for i, row in enumerate(rows_in):
        if isinstance(row, np.ndarray):
            row = list(row)
        if not isinstance(row, (list, tuple)) or len(row) != 4:
            got = f"{len(row)} numbers" if isinstance(row, (list, tuple)) else kind_of(row)
            raise ParameterError(f"{key}[{i}]", f"must be a row [t, x, y, z] of 4 numbers; got {got}")
        t = _real(f"{key}[{i}][0]", row[0], time)
        xyz = tuple(
            _real(f"{key}[{i}][{j}]", v, dataclasses.replace(_POSITION, kind="real"))
            for j, v in enumerate(row[1:], start=1)
        )
        rows.append((t,) + xyz)
    for i in range(1, len(rows)):
        if not rows[i][0] > rows[i - 1][0]:
            raise ParameterError(
                f"{key}[{i}]", f"times must increase strictly; t = {rows[i][0]!r} follows t = {rows[i - 1][0]!r}"
            )
    return tuple(rows)


def check_value(key: str, value, context: Context = None) -> Any:
    """``value`` checked against the rule of ``key`` and returned in the form
    a record stores (float, int, bool, str, tuples). Sizes that depend on the
    arm (x0, Q, P0: 3N; R: 3M; psp, sensor points: up to N) are those of
    ``context`` (a Scenario, a Sizes or None for N = M = 1; see
    :func:`sizes_of`). Raises ParameterError."""
    rule = sized(rule_for(key), sizes_of(context))
    kind = rule.kind
    if kind == "real":
        return _real(key, value, rule)
    if kind == "integer":
        return _integer(key, value, rule)
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(key, f"must be true or false; got {show(value)} ({kind_of(value)})")
        return bool(value)
    if kind == "string":
        if not isinstance(value, str):
            raise ParameterError(key, f"must be a string; got {show(value)} ({kind_of(value)})")
        if len(value) > rule.hi:
            raise ParameterError(key, f"must have at most {rule.hi} characters; got {len(value)}")
        return value
    if kind in ("choice", "planner"):
        choices = _choices(rule)
        if not isinstance(value, str) or value not in choices:
            close = _closest(value, choices) if isinstance(value, str) else ""
            raise ParameterError(key, f"must be one of {', '.join(choices)}; got {show(value)}{close}")
        return value
    if kind == "vector":
        return _vector(key, value, rule)
    if kind == "covariance":
        return _covariance(key, value, rule)
    if kind == "psp":
        return _psp(key, value, rule)
    if kind == "points":
        return _points(key, value, rule)
    if kind == "segments":
        return _segments(key, value, rule)
    if kind == "waypoints":
        return _waypoints(key, value, rule)
    if kind == "x0":
        lengths = f'"random" or {rule.size} tendon lengths {rule.what} (m)'
        if isinstance(value, str):
            if value != "random":
                raise ParameterError(key, f"must be {lengths}; got {show(value)}")
            return value
        if not isinstance(value, (list, tuple, np.ndarray)):
            raise ParameterError(key, f"must be {lengths}; got {show(value)} ({kind_of(value)})")
        return _vector(key, value, dataclasses.replace(rule, kind="vector"))
    if kind == "circle":
        period = _real(key, value, rule)
        if period == 0.0:
            raise ParameterError(key, "must not be 0 (s per revolution; negative turns clockwise)")
        return period
    raise AssertionError(kind)


def _choices(rule: Rule) -> Tuple[str, ...]:
    if rule.kind == "planner":
        from .planning import names  # at call time: a planner registered later is listed

        return names()
    return rule.choices


def _closest(value: str, options) -> str:
    import difflib

    close = difflib.get_close_matches(value, options, n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


# --------------------------------------------------------------------------
# records: each field by its rule, then the rules that join fields


def _check_limits(robot, prefix: str, given) -> None:
    """The rules joining one segment's fields (a RobotParams' own d, q0,
    q_min, q_max, or a SegmentParams'): q_min < q_max, q0 inside them, and a
    bend the limits allow of at most MAX_BEND: with lengths in [q_min, q_max] the bend angle
    sqrt(2 sum_{i<j} (l_i - l_j)^2) / (3 d) is largest, 2 (q_max - q_min) / (3 d),
    at two lengths on one limit and the third on the other."""
    if robot.q_min >= robot.q_max:
        key = f"{prefix}.q_min" if "q_min" in given else f"{prefix}.q_max"
        raise ParameterError(key, f"q_min must be < q_max; got q_min = {robot.q_min!r}, q_max = {robot.q_max!r}")
    for i, length in enumerate(robot.q0):
        if not robot.q_min <= length <= robot.q_max:
            bound = "q_min" if length < robot.q_min else "q_max"
            key = f"{prefix}.q0" if "q0" in given or bound not in given else f"{prefix}.{bound}"
            raise ParameterError(
                key, f"q0[{i}] = {length!r} is outside [q_min, q_max] = [{robot.q_min!r}, {robot.q_max!r}]"
            )
    bend = 2.0 * (robot.q_max - robot.q_min) / (3.0 * robot.d)
    if bend > MAX_BEND:
        name = next((n for n in ("d", "q_max", "q_min") if n in given), "d")
        raise ParameterError(
            f"{prefix}.{name}",
            f"the length limits allow a bend of 2 (q_max - q_min) / (3 d) = {bend:.3g} rad; "
            f"at most {MAX_BEND:.4g} rad (one full turn)",
        )


def _check_obstacle(obstacle: ObstacleSpec, prefix: str, given) -> None:
    """Waypoints define the motion: the position is their first point and the
    velocity is zero."""
    if obstacle.waypoints is None:
        return
    if tuple(obstacle.position) != tuple(obstacle.waypoints[0][1:]):
        raise ParameterError(
            f"{prefix}.position",
            f"must be the first waypoint's position {obstacle.waypoints[0][1:]!r} "
            f"when waypoints are given; got {obstacle.position!r}",
        )
    if any(obstacle.velocity):
        raise ParameterError(
            f"{prefix}.velocity", "cannot be given together with waypoints (the waypoints define the motion)"
        )


_CROSS_RULES: Dict[str, Callable[[Any, str, Set[str]], None]] = {
    "robot": _check_limits,
    "robot.segments": _check_limits,
    "obstacles": _check_obstacle,
}

#: The field of a table that sets N or M, and the tables whose sizes follow from it.
_SIZE_FIELDS: Dict[str, Tuple[str, Tuple[str, ...]]] = {
    "robot": ("segments", ("sensor", "estimator", "field")),
    "sensor": ("points", ("estimator",)),
}


def _check_dependents(table: str, result, scenario: Scenario) -> None:
    """After a change of ``robot.segments`` (N) or ``sensor.points`` (M) to
    ``result``: the scenario's records whose sizes follow from it still fit.
    A misfit is named by the changed key."""
    name, dependents = _SIZE_FIELDS[table]
    changed = dataclasses.replace(scenario, **{table: result})
    sizes = sizes_of(changed)
    for dependent in dependents:
        try:
            check_record(dependent, getattr(changed, dependent), sizes)
        except ParameterError as exc:
            raise ParameterError(f"{table}.{name}", f"{exc.key} no longer fits: {exc.problem}") from None


def _table_of(prefix: str) -> str:
    return re.sub(r"\[\d+\]$", "", prefix)


def check_changes(prefix: str, record, changes: Mapping[str, Any], context: Context = None) -> Any:
    """``record`` with ``changes`` applied, every changed value checked by
    its rule and the record's cross-field rules checked; ``prefix`` is the
    record's dotted key (``field``, ``obstacles[2]``). Unknown names and
    refused values raise ParameterError; ``record`` itself never changes.

    ``context`` gives N and M for the sized rules (:func:`sizes_of`). When it
    is the Scenario the record belongs to (a live change), a change of
    ``robot.segments`` or ``sensor.points`` is also refused if the
    scenario's x0, Q, P0, R, psp or sensor points no longer fit the new N or
    M (named by the changed key: ``sensor.points: estimator.R no longer
    fits: ...``)."""
    sizes = sizes_of(context)
    table = _table_of(prefix)
    names = [f.name for f in dataclasses.fields(record)]
    values: Dict[str, Any] = {}
    for name, value in changes.items():
        if name not in names:
            raise ParameterError(f"{prefix}.{name}", f"unknown parameter (valid: {', '.join(names)})")
        if table == "obstacles" and name == "waypoints" and value is None:
            values[name] = None
            continue
        values[name] = check_value(f"{prefix}.{name}", value, sizes)
    result = dataclasses.replace(record, **values)
    cross = _CROSS_RULES.get(table)
    if cross is not None:
        cross(result, prefix, set(changes))
    if isinstance(context, Scenario) and prefix in _SIZE_FIELDS and _SIZE_FIELDS[prefix][0] in changes:
        _check_dependents(prefix, result, context)
    return result


def check_record(prefix: str, record, context: Context = None):
    """Every field of ``record`` (a RobotParams, ..., an ObstacleSpec)
    checked and normalised; ``prefix`` and ``context`` as in
    :func:`check_changes`."""
    expected = _RECORDS.get(_table_of(prefix))
    if expected is None or not isinstance(record, expected):
        name = expected.__name__ if expected else "record"
        article = "an" if name[0] in "AEIOU" else "a"
        raise ParameterError(prefix, f"must be {article} {name}; got {show(record)} ({kind_of(record)})")
    fields = {f.name: getattr(record, f.name) for f in dataclasses.fields(expected)}
    return check_changes(prefix, record, fields, context)


def _check_target(target, dt: float):
    if target is None:
        return None
    if not isinstance(target, TargetSpec):
        raise ParameterError("target", f"must be a TargetSpec or None; got {show(target)} ({kind_of(target)})")
    if target.position is not None and target.circle is not None:
        raise ParameterError("target", "give either position or a [target.circle] table, not both")
    if target.position is not None:
        return TargetSpec(position=check_value("target.position", target.position))
    if target.circle is None:
        return target
    circle = check_record("target.circle", target.circle)
    if abs(circle.period) < dt:
        raise ParameterError(
            "target.circle.period", f"must be at least dt = {dt!r} s in magnitude; got {circle.period!r}"
        )
    return TargetSpec(circle=circle)


def check_run_length(duration: float, dt: float, key: str = "duration") -> None:
    """duration / dt must give at least one tick and at most MAX_STEPS."""
    steps = duration / dt
    if steps > MAX_STEPS:
        raise ParameterError(
            key, f"duration {duration!r} s at dt = {dt!r} s gives {steps:.3g} steps; at most {MAX_STEPS} are allowed"
        )
    if round(steps) < 1:
        raise ParameterError(key, f"duration {duration!r} s is shorter than one tick (dt = {dt!r} s)")


def check_scenario(scenario: Scenario) -> Scenario:
    """Every value of ``scenario`` checked by its rule, with the rules that
    join values (run length, circle period >= dt, at most MAX_OBSTACLES, the
    sizes that follow from the robot's N segments and the sensor's M points);
    returns the scenario in normal form (floats, tuples). Raises ParameterError."""
    if not isinstance(scenario, Scenario):
        raise ParameterError("scenario", f"must be a Scenario; got {show(scenario)} ({kind_of(scenario)})")
    top = {
        name: check_value(name, getattr(scenario, name))
        for name in ("name", "description", "duration", "dt", "seed", "planner")
    }
    robot = check_record("robot", scenario.robot)
    sensor = check_record("sensor", scenario.sensor, Sizes(segments=robot.n_segments))
    sizes = sizes_of(dataclasses.replace(scenario, robot=robot, sensor=sensor))
    tables = {"robot": robot, "sensor": sensor}
    for name in ("estimator", "field", "safety"):
        tables[name] = check_record(name, getattr(scenario, name), sizes)
    check_run_length(top["duration"], top["dt"])
    obstacles = scenario.obstacles
    if not isinstance(obstacles, (tuple, list)):
        raise ParameterError(
            "obstacles", f"must be a tuple of ObstacleSpec; got {show(obstacles)} ({kind_of(obstacles)})"
        )
    if len(obstacles) > MAX_OBSTACLES:
        raise ParameterError("obstacles", f"at most {MAX_OBSTACLES} obstacles are allowed; got {len(obstacles)}")
    checked = tuple(check_record(f"obstacles[{i}]", o) for i, o in enumerate(obstacles))
    return Scenario(**top, **tables, target=_check_target(scenario.target, top["dt"]), obstacles=checked)


def check_seed(seed, key: str = "seed") -> int:
    """A seed: an integer with 0 <= seed < MAX_SEED (``key`` names it in messages)."""
    return _integer(key, seed, RULES["seed"])


def check_count(key: str, value, most: int) -> int:
    """A count: an integer with 0 <= value <= most."""
    return _integer(key, value, Rule("integer", 0, most))


def check_index(index, count: int, what: str = "obstacle") -> int:
    """An index into ``count`` things: an integer with 0 <= index < count."""
    if not isinstance(index, (int, np.integer)) or isinstance(index, (bool, np.bool_)):
        raise ParameterError(f"{what} index", f"must be an integer; got {show(index)} ({kind_of(index)})")
    if not 0 <= int(index) < count:
        raise ParameterError(f"{what} index", f"no {what} {show(index)}: there are {count}")
    return int(index)
