"""Scenario files: TOML in, a validated :class:`~continuum.params.Scenario` out.

A scenario file is TOML (issue 2, section 5). Every key is optional; what a
file leaves out takes the default of :mod:`continuum.params`. The built-in
scenarios (``zero-input``, ``circle``, ``obstacle-tip``, ``obstacle-mid-x``,
``obstacle-mid-y``) are TOML files under ``continuum/builtin_scenarios/`` and
go through the same parser as user files.

Every problem is reported as a :class:`ScenarioError` whose text is one line
``<file>: <key>: <problem>``, the key dotted as in the file
(``estimator.R``, ``obstacles[1].velocity``; obstacles count from 0).

Layout (all tables optional)::

    name, description, duration, dt, seed, planner        top level
    [robot]      d, radius, q0, q_min, q_max, speed_max, process_sigma
    [estimator]  Q, R, P0 (number times I, or 3x3), x0 ("random" or 3 numbers), iterations
    [sensor]     sigma, dropout
    [field]      c, eta, rho0, psp
    [safety]     the fields of SafetyParams (the safe planner's settings)
    [target]     position = [x, y, z]  or  [target.circle] center, radius, period
    [[obstacles]] radius, position, velocity  or  radius, waypoints = [[t, x, y, z], ...]
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import sys
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Optional, Tuple, Union

from .params import (
    PAPER_TABLE_I,
    PLANNERS,
    CircleTarget,
    EstimatorParams,
    FieldParams,
    ObstacleSpec,
    RobotParams,
    SafetyParams,
    Scenario,
    SensorParams,
    TargetSpec,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "ScenarioError",
    "BUILTIN_NAMES",
    "MAX_STEPS",
    "COVARIANCE_RANGE",
    "builtin_names",
    "builtin_path",
    "describe",
    "load_scenario",
    "parse_scenario",
    "paper_preset",
    "with_overrides",
    "dump_scenario",
]

#: The built-in scenarios, in the order of docs/TEAM.md (Fig. 5, 6, 7, 8a, 8b).
BUILTIN_NAMES: Tuple[str, ...] = ("zero-input", "circle", "obstacle-tip", "obstacle-mid-x", "obstacle-mid-y")

#: Longest run a scenario may ask for, in ticks (duration / dt).
MAX_STEPS = 10_000_000

#: Covariance eigenvalues a file may give, m^2: beyond these the filter's
#: arithmetic overflows or underflows (P0 = 1e300 crashes the EKF's S inverse).
COVARIANCE_RANGE = (1e-24, 1.0)

_TOP_KEYS = ("name", "description", "duration", "dt", "seed", "planner",
             "robot", "estimator", "sensor", "field", "safety", "target", "obstacles")
_TABLES = ("robot", "estimator", "sensor", "field", "safety", "target")


class ScenarioError(Exception):
    """A scenario that cannot be used. ``str()`` is one line:
    ``<source>: <key>: <problem>`` (``<source>: <problem>`` when no key applies).

    Attributes ``source`` (file or built-in name), ``key`` (dotted, or None)
    and ``problem`` keep the parts apart for callers that lay them out.
    """

    def __init__(self, source, key: Optional[str], problem: str):
        self.source = str(source)
        self.key = key
        self.problem = " ".join(str(problem).split())
        parts = [self.source] + ([key] if key else []) + [self.problem]
        super().__init__(": ".join(parts))


# --------------------------------------------------------------------------
# value readers: each checks one TOML value and names the key when it fails


def _kind(value) -> str:
    """What a TOML value is, for messages (bool before int: bool is an int in Python)."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _real(src, key, value, unit: str = "") -> float:
    """A finite number (integer or float; a boolean is not a number)."""
    if not _is_number(value):
        raise ScenarioError(src, key, f"must be a number{unit and f' ({unit})'}; got {_show(value)} ({_kind(value)})")
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(src, key, f"must be a finite number; got {value!r}")
    return x


def _positive(src, key, value, unit: str = "") -> float:
    x = _real(src, key, value, unit)
    if not x > 0.0:
        raise ScenarioError(src, key, f"must be > 0{unit and f' ({unit})'}; got {x!r}")
    return x


def _non_negative(src, key, value, unit: str = "") -> float:
    x = _real(src, key, value, unit)
    if x < 0.0:
        raise ScenarioError(src, key, f"must be >= 0{unit and f' ({unit})'}; got {x!r}")
    return x


def _integer(src, key, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(src, key, f"must be an integer; got {_show(value)} ({_kind(value)})")
    return int(value)


def _string(src, key, value) -> str:
    if not isinstance(value, str):
        raise ScenarioError(src, key, f"must be a string; got {_show(value)} ({_kind(value)})")
    return value


def _vector(src, key, value, n: int = 3, what: str = "[x, y, z] (m)") -> Tuple[float, ...]:
    """An array of n finite numbers."""
    if not isinstance(value, list):
        raise ScenarioError(src, key, f"must be an array of {n} numbers {what}; got {_show(value)} ({_kind(value)})")
    if len(value) != n:
        raise ScenarioError(src, key, f"must have {n} numbers {what}; got {len(value)}")
    return tuple(_real(src, f"{key}[{i}]", v) for i, v in enumerate(value))


def _table(src, key, value) -> Mapping[str, Any]:
    if not isinstance(value, dict):
        raise ScenarioError(src, key, f"must be a table ([{key}]); got {_show(value)} ({_kind(value)})")
    return value


def _check_keys(src, prefix: str, table: Mapping[str, Any], allowed) -> None:
    """Reject keys not in ``allowed``, suggesting the closest valid one."""
    allowed = tuple(allowed)
    for name in table:
        if name in allowed:
            continue
        key = f"{prefix}.{name}" if prefix else name
        is_table = isinstance(table[name], (dict, list)) and not prefix
        by_case = [a for a in allowed if a.lower() == name.lower()]
        close = by_case or difflib.get_close_matches(name, allowed, n=1, cutoff=0.6)
        if close:
            hint = f"did you mean {close[0]!r}?"
        else:
            hint = "valid keys: " + ", ".join(allowed)
        what = "unknown top-level table" if is_table and isinstance(table[name], dict) else "unknown key"
        raise ScenarioError(src, key, f"{what}; {hint}")


def _covariance(src, key, value):
    """A covariance: a positive number (times I) or a 3x3 symmetric positive
    definite array. Returns a float or a tuple of 3 tuples (as params stores it)."""
    if _is_number(value):
        x = _real(src, key, value, "m^2")
        matrix = x
    elif isinstance(value, list):
        if len(value) != 3 or not all(isinstance(row, list) and len(row) == 3 for row in value):
            shape = f"{len(value)} entries" if not all(isinstance(r, list) for r in value) else \
                "rows of lengths " + ", ".join(str(len(r)) for r in value)
            raise ScenarioError(src, key, f"must be a number (times I) or a 3x3 array of numbers; got {shape}")
        matrix = tuple(tuple(_real(src, f"{key}[{i}][{j}]", v) for j, v in enumerate(row)) for i, row in enumerate(value))
    else:
        raise ScenarioError(src, key, f"must be a number (times I) or a 3x3 array of numbers; got {_show(value)} ({_kind(value)})")
    from .estimation import as_covariance  # lazily: it imports filterpy (~1 s)

    try:
        arr = as_covariance(matrix, key)
    except ValueError as exc:
        msg = str(exc)
        if msg.startswith(key + " "):
            msg = msg[len(key) + 1:]
        raise ScenarioError(src, key, msg) from None
    import numpy as np

    eig = np.linalg.eigvalsh(arr)
    lo, hi = COVARIANCE_RANGE
    if eig[0] < lo or eig[-1] > hi:
        raise ScenarioError(src, key, f"eigenvalues must lie in [{lo:g}, {hi:g}] m^2 (a std from 1e-12 m to 1 m); "
                                      f"got {eig[0]:.3g} .. {eig[-1]:.3g}")
    return matrix


def _by_default(src, key, value, default):
    """A value typed by a field's default (for fields without a dedicated
    reader): a bool wants a boolean, a string a string, an int an integer
    >= 0, a float a finite number >= 0."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ScenarioError(src, key, f"must be true or false; got {_show(value)} ({_kind(value)})")
        return value
    if isinstance(default, str):
        return _string(src, key, value)
    if isinstance(default, int):
        n = _integer(src, key, value)
        if n < 0:
            raise ScenarioError(src, key, f"must be >= 0; got {n}")
        return n
    if isinstance(default, float):
        return _non_negative(src, key, value)
    raise ScenarioError(src, key, "cannot be set from a scenario file")


def _rest(src, prefix: str, table, record, handled) -> dict:
    """Values for the fields of ``record`` that ``handled`` does not cover."""
    return {name: _by_default(src, f"{prefix}.{name}", v, getattr(record, name))
            for name, v in table.items() if name not in handled}


def _closest_hint(value: str, options) -> str:
    close = difflib.get_close_matches(value, options, n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


# --------------------------------------------------------------------------
# the tables


def _parse_robot(src, table) -> RobotParams:
    _check_keys(src, "robot", table, [f.name for f in dataclasses.fields(RobotParams)])
    base = RobotParams()
    readers = {
        "d": lambda k, v: _positive(src, k, v, "m"),
        "radius": lambda k, v: _non_negative(src, k, v, "m"),
        "q0": lambda k, v: _vector(src, k, v, 3, "[l1, l2, l3] (m)"),
        "q_min": lambda k, v: _positive(src, k, v, "m"),
        "q_max": lambda k, v: _positive(src, k, v, "m"),
        "speed_max": lambda k, v: _positive(src, k, v, "m/s"),
        "process_sigma": lambda k, v: _non_negative(src, k, v, "m"),
    }
    values = {name: readers[name](f"robot.{name}", v) for name, v in table.items() if name in readers}
    values.update(_rest(src, "robot", table, base, readers))
    robot = dataclasses.replace(base, **values)
    if robot.q_min >= robot.q_max:
        key = "robot.q_min" if "q_min" in table else "robot.q_max"
        raise ScenarioError(src, key, f"q_min must be < q_max; got q_min = {robot.q_min!r}, q_max = {robot.q_max!r}")
    for i, l in enumerate(robot.q0):
        if not (robot.q_min <= l <= robot.q_max):
            bound = "robot.q_min" if l < robot.q_min else "robot.q_max"
            raise ScenarioError(src, "robot.q0" if "q0" in table else bound,
                                f"q0[{i}] = {l!r} is outside [q_min, q_max] = [{robot.q_min!r}, {robot.q_max!r}]")
    return robot


def _parse_estimator(src, table) -> EstimatorParams:
    _check_keys(src, "estimator", table, [f.name for f in dataclasses.fields(EstimatorParams)])
    values = {}
    for name in ("Q", "R", "P0"):
        if name in table:
            values[name] = _covariance(src, f"estimator.{name}", table[name])
    if "x0" in table:
        v = table["x0"]
        if isinstance(v, str):
            if v != "random":
                raise ScenarioError(src, "estimator.x0", f'must be "random" or 3 tendon lengths [l1, l2, l3] (m); got {v!r}')
            values["x0"] = v
        elif isinstance(v, list):
            x0 = _vector(src, "estimator.x0", v, 3, "[l1, l2, l3] (m)")
            for i, l in enumerate(x0):
                if l <= 0.0:
                    raise ScenarioError(src, f"estimator.x0[{i}]", f"a tendon length must be > 0 (m); got {l!r}")
            values["x0"] = x0
        else:
            raise ScenarioError(src, "estimator.x0", f'must be "random" or 3 tendon lengths [l1, l2, l3] (m); got {_show(v)} ({_kind(v)})')
    if "iterations" in table:
        n = _integer(src, "estimator.iterations", table["iterations"])
        if n < 1:
            raise ScenarioError(src, "estimator.iterations", f"must be >= 1 (1 = eq. (22) as printed); got {n}")
        values["iterations"] = n
    base = EstimatorParams()
    values.update(_rest(src, "estimator", table, base, ("Q", "R", "P0", "x0", "iterations")))
    return dataclasses.replace(base, **values)


def _parse_sensor(src, table) -> SensorParams:
    _check_keys(src, "sensor", table, [f.name for f in dataclasses.fields(SensorParams)])
    values = {}
    if "sigma" in table:
        values["sigma"] = _non_negative(src, "sensor.sigma", table["sigma"], "m")
    if "dropout" in table:
        p = _real(src, "sensor.dropout", table["dropout"])
        if not 0.0 <= p <= 1.0:
            raise ScenarioError(src, "sensor.dropout", f"must be a probability in [0, 1]; got {p!r}")
        values["dropout"] = p
    base = SensorParams()
    values.update(_rest(src, "sensor", table, base, ("sigma", "dropout")))
    return dataclasses.replace(base, **values)


def _parse_field(src, table) -> FieldParams:
    _check_keys(src, "field", table, [f.name for f in dataclasses.fields(FieldParams)])
    values = {}
    if "c" in table:
        values["c"] = _positive(src, "field.c", table["c"], "1/s")
    if "eta" in table:
        values["eta"] = _non_negative(src, "field.eta", table["eta"])
    if "rho0" in table:
        values["rho0"] = _positive(src, "field.rho0", table["rho0"], "m")
    if "psp" in table:
        v = table["psp"]
        if not isinstance(v, list) or not v:
            raise ScenarioError(src, "field.psp", f"must be a non-empty array of xi in (0, 1]; got {_show(v)}")
        psp = []
        for i, x in enumerate(v):
            xi = _real(src, f"field.psp[{i}]", x)
            if not 0.0 < xi <= 1.0:
                raise ScenarioError(src, f"field.psp[{i}]", f"must lie in (0, 1] (1 = tip); got {xi!r}")
            psp.append(xi)
        values["psp"] = tuple(psp)
    base = FieldParams()
    values.update(_rest(src, "field", table, base, ("c", "eta", "rho0", "psp")))
    return dataclasses.replace(base, **values)


def _parse_safety(src, table) -> SafetyParams:
    """SafetyParams fields, typed by their defaults (so new fields of the safe
    planner are accepted without a change here): a bool wants a boolean, a
    string a string, a number a finite number >= 0."""
    base = SafetyParams()
    _check_keys(src, "safety", table, [f.name for f in dataclasses.fields(SafetyParams)])
    return dataclasses.replace(base, **_rest(src, "safety", table, base, ()))


def _parse_target(src, table) -> Optional[TargetSpec]:
    _check_keys(src, "target", table, ["position", "circle"])
    if "position" in table and "circle" in table:
        raise ScenarioError(src, "target", "give either position or a [target.circle] table, not both")
    if "position" in table:
        return TargetSpec(position=_vector(src, "target.position", table["position"]))
    if "circle" in table:
        circle = _table(src, "target.circle", table["circle"])
        _check_keys(src, "target.circle", circle, [f.name for f in dataclasses.fields(CircleTarget)])
        values = {}
        if "center" in circle:
            values["center"] = _vector(src, "target.circle.center", circle["center"])
        if "radius" in circle:
            values["radius"] = _non_negative(src, "target.circle.radius", circle["radius"], "m")
        if "period" in circle:
            period = _real(src, "target.circle.period", circle["period"], "s")
            if period == 0.0:
                raise ScenarioError(src, "target.circle.period", "must not be 0 (s per revolution; negative turns clockwise)")
            values["period"] = period
        return TargetSpec(circle=dataclasses.replace(CircleTarget(), **values))
    return None  # an empty [target]: hold the initial tip position


def _parse_waypoints(src, key, value) -> Tuple[Tuple[float, float, float, float], ...]:
    if not isinstance(value, list) or not value:
        raise ScenarioError(src, key, f"must be a non-empty array of rows [t, x, y, z]; got {_show(value)}")
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != 4:
            got = f"{len(row)} numbers" if isinstance(row, list) else _kind(row)
            raise ScenarioError(src, f"{key}[{i}]", f"must be a row [t, x, y, z] of 4 numbers; got {got}")
        rows.append(tuple(_real(src, f"{key}[{i}][{j}]", v) for j, v in enumerate(row)))
    for i in range(1, len(rows)):
        if not rows[i][0] > rows[i - 1][0]:
            raise ScenarioError(src, f"{key}[{i}]", f"times must increase strictly; t = {rows[i][0]!r} follows t = {rows[i - 1][0]!r}")
    return tuple(rows)


def _parse_obstacle(src, key, table) -> ObstacleSpec:
    table = _table(src, key, table)
    _check_keys(src, key, table, [f.name for f in dataclasses.fields(ObstacleSpec)])
    values = {}
    if "radius" in table:
        values["radius"] = _non_negative(src, f"{key}.radius", table["radius"], "m")
    if "waypoints" in table:
        for other in ("velocity", "position"):
            if other in table:
                raise ScenarioError(src, f"{key}.{other}", f"cannot be given together with waypoints (the waypoints define the motion)")
        wp = _parse_waypoints(src, f"{key}.waypoints", table["waypoints"])
        values["waypoints"] = wp
        values["position"] = tuple(wp[0][1:])
    else:
        if "position" in table:
            values["position"] = _vector(src, f"{key}.position", table["position"])
        if "velocity" in table:
            values["velocity"] = _vector(src, f"{key}.velocity", table["velocity"], 3, "[vx, vy, vz] (m/s)")
    return dataclasses.replace(ObstacleSpec(), **values)


def parse_scenario(mapping: Mapping[str, Any], source: str = "<scenario>", default_name: Optional[str] = None) -> Scenario:
    """Validate a TOML mapping (as :func:`tomllib.load` returns it) into a Scenario.

    ``source`` names the file in error messages; ``default_name`` is the
    scenario's name when the mapping has no ``name`` (default ``"custom"``).
    Raises :class:`ScenarioError` for the first problem found.
    """
    src = str(source)
    if not isinstance(mapping, Mapping):
        raise ScenarioError(src, None, f"a scenario must be a table of keys; got {_kind(mapping)}")
    _check_keys(src, "", mapping, _TOP_KEYS)
    for name in _TABLES:
        if name in mapping:
            _table(src, name, mapping[name])
    values: dict = {"name": default_name or Scenario.name}
    if "name" in mapping:
        values["name"] = _string(src, "name", mapping["name"])
    if "description" in mapping:
        values["description"] = _string(src, "description", mapping["description"])
    if "duration" in mapping:
        values["duration"] = _positive(src, "duration", mapping["duration"], "s")
    if "dt" in mapping:
        values["dt"] = _positive(src, "dt", mapping["dt"], "s")
    if "seed" in mapping:
        seed = _integer(src, "seed", mapping["seed"])
        if seed < 0:
            raise ScenarioError(src, "seed", f"must be >= 0; got {seed}")
        values["seed"] = seed
    if "planner" in mapping:
        planner = _string(src, "planner", mapping["planner"])
        if planner not in PLANNERS:
            raise ScenarioError(src, "planner", f"must be one of {', '.join(PLANNERS)}; got {planner!r}{_closest_hint(planner, PLANNERS)}")
        values["planner"] = planner
    parsers = {"robot": _parse_robot, "estimator": _parse_estimator, "sensor": _parse_sensor,
               "field": _parse_field, "safety": _parse_safety}
    for name, parse in parsers.items():
        if name in mapping:
            values[name] = parse(src, mapping[name])
    if "target" in mapping:
        values["target"] = _parse_target(src, mapping["target"])
    if "obstacles" in mapping:
        obstacles = mapping["obstacles"]
        if not isinstance(obstacles, list):
            raise ScenarioError(src, "obstacles", f"must be an array of tables ([[obstacles]] blocks); got {_kind(obstacles)}")
        values["obstacles"] = tuple(_parse_obstacle(src, f"obstacles[{i}]", o) for i, o in enumerate(obstacles))
    scenario = Scenario(**values)
    _check_run_length(src, scenario, "duration")
    return scenario


def _check_run_length(src, scenario: Scenario, key: str) -> None:
    """duration / dt must give at least one tick and at most MAX_STEPS."""
    steps = scenario.duration / scenario.dt
    if steps > MAX_STEPS:
        raise ScenarioError(src, key, f"duration {scenario.duration!r} s at dt = {scenario.dt!r} s gives {steps:.3g} steps; at most {MAX_STEPS} are allowed")
    if round(steps) < 1:
        raise ScenarioError(src, key, f"duration {scenario.duration!r} s is shorter than one tick (dt = {scenario.dt!r} s)")


# --------------------------------------------------------------------------
# files and built-ins


def builtin_names() -> Tuple[str, ...]:
    """Names of the built-in scenarios (docs/TEAM.md order)."""
    return BUILTIN_NAMES


def builtin_path(name: str):
    """The packaged TOML file of a built-in scenario (a Traversable)."""
    if name not in BUILTIN_NAMES:
        raise ScenarioError(name, None, _unknown_name_message(name))
    return resources.files("continuum").joinpath("builtin_scenarios", f"{name}.toml")


def _unknown_name_message(name: str) -> str:
    hint = _closest_hint(name, BUILTIN_NAMES)
    return f"no such built-in scenario or file{hint} (built-ins: {', '.join(BUILTIN_NAMES)}; or give a path to a .toml file)"


def _read_toml(src: str, data: bytes) -> Mapping[str, Any]:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(src, None, f"not UTF-8 text (byte {exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(src, None, f"invalid TOML: {exc}") from None


def _looks_like_path(text: str) -> bool:
    return text.endswith(".toml") or "/" in text or "\\" in text or Path(text).is_file()


def load_scenario(name_or_path: Union[str, Path]) -> Scenario:
    """A built-in scenario by name, or a TOML file by path, validated.

    A bare name that is a built-in wins over a file of that name in the
    working directory (give ``./name`` for the file). A file without ``name``
    is named after its stem. Raises :class:`ScenarioError`.
    """
    if isinstance(name_or_path, str) and name_or_path in BUILTIN_NAMES:
        ref = builtin_path(name_or_path)
        return parse_scenario(_read_toml(str(ref), ref.read_bytes()), str(ref), name_or_path)
    text = str(name_or_path)
    if not isinstance(name_or_path, Path) and not _looks_like_path(text):
        raise ScenarioError(text, None, _unknown_name_message(text))
    path = Path(text)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(text, None, "no such file") from None
    except IsADirectoryError:
        raise ScenarioError(text, None, "is a directory, not a scenario file") from None
    except OSError as exc:
        raise ScenarioError(text, None, f"cannot read: {exc.strerror or exc}") from None
    return parse_scenario(_read_toml(text, data), text, path.stem)


def describe(name: str) -> str:
    """One line about a built-in scenario: its file's ``description``."""
    scenario = load_scenario(name) if name in BUILTIN_NAMES else None
    if scenario is None:
        raise ScenarioError(name, None, _unknown_name_message(name))
    lines = scenario.description.strip().splitlines()
    return lines[0] if lines else ""


# --------------------------------------------------------------------------
# derived scenarios


def paper_preset(scenario: Scenario) -> Scenario:
    """The same scenario with the paper's settings: planner ``paper``,
    Table I's Q = 1e-10 I, R = 2.5e-7 I, c = 2, eta = 2e-9, rho0 = 0.065 m,
    and the EKF update of eq. (22) as printed (one pass, ``iterations = 1``).

    (Table I's R does not match the simulated sigma = 1e-4 of section IV; the
    sensor is left as the scenario has it, so the filter is mistuned on
    purpose, as printed. GUIDE.md section 3.)
    """
    t1 = PAPER_TABLE_I
    estimator = dataclasses.replace(scenario.estimator, Q=t1["Q"], R=t1["R"])
    if hasattr(estimator, "iterations"):
        estimator = dataclasses.replace(estimator, iterations=1)  # eq. (22): one linearised update
    return dataclasses.replace(
        scenario,
        planner="paper",
        estimator=estimator,
        field=dataclasses.replace(scenario.field, c=t1["c"], eta=t1["eta"], rho0=t1["rho0"]),
    )


def with_overrides(scenario: Scenario, source: str, *, seed: Optional[int] = None,
                   planner: Optional[str] = None, duration: Optional[float] = None) -> Scenario:
    """Command-line overrides, validated like the file's keys (the key named in
    an error is the flag: ``--seed``, ``--planner``, ``--duration``)."""
    changes: dict = {}
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(source, "--seed", f"must be an integer >= 0; got {seed!r}")
        changes["seed"] = seed
    if planner is not None:
        if planner not in PLANNERS:
            raise ScenarioError(source, "--planner", f"must be one of {', '.join(PLANNERS)}; got {planner!r}")
        changes["planner"] = planner
    if duration is not None:
        if isinstance(duration, bool) or not _is_number(duration) or not math.isfinite(duration) or duration <= 0:
            raise ScenarioError(source, "--duration", f"must be a finite number of seconds > 0; got {duration!r}")
        changes["duration"] = float(duration)
    result = dataclasses.replace(scenario, **changes)
    _check_run_length(source, result, "--duration" if duration is not None else "duration")
    return result


# --------------------------------------------------------------------------
# writing a scenario back to TOML (the app saves its live scenario this way)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write a non-finite number to a scenario file: {value!r}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # JSON's escapes are valid TOML basic-string escapes
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ValueError(f"cannot write {type(value).__name__} to a scenario file")


def _toml_table(header: str, record) -> list:
    lines = [f"\n[{header}]"]
    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        if value is not None:  # TOML has no null: an unset optional keeps its default
            lines.append(f"{f.name} = {_toml_value(value)}")
    return lines


def dump_scenario(scenario: Scenario) -> str:
    """A complete TOML file for ``scenario``; ``parse_scenario`` of it gives
    the same Scenario back (floats are written with repr, exactly)."""
    lines = [f"{k} = {_toml_value(getattr(scenario, k))}" for k in ("name", "description", "duration", "dt", "seed", "planner")]
    for name in ("robot", "estimator", "sensor", "field", "safety"):
        lines += _toml_table(name, getattr(scenario, name))
    target = scenario.target
    if target is not None and target.position is not None:
        lines += ["\n[target]", f"position = {_toml_value(target.position)}"]
    elif target is not None and target.circle is not None:
        lines += _toml_table("target.circle", target.circle)
    for obstacle in scenario.obstacles:
        lines += ["\n[[obstacles]]", f"radius = {_toml_value(obstacle.radius)}"]
        if obstacle.waypoints:
            lines.append(f"waypoints = {_toml_value(obstacle.waypoints)}")
        else:
            lines.append(f"position = {_toml_value(obstacle.position)}")
            lines.append(f"velocity = {_toml_value(obstacle.velocity)}")
    return "\n".join(lines) + "\n"
