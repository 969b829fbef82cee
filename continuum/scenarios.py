"""Scenario files: TOML in, a validated :class:`~continuum.params.Scenario` out.

A scenario file is TOML. Every key is optional; what a
file leaves out takes the default of :mod:`continuum.params`. The built-in
scenarios (``zero-input``, ``circle``, ``obstacle-tip``, ``obstacle-mid-x``,
``obstacle-mid-y``) are TOML files under ``continuum/builtin_scenarios/`` and
go through the same parser as user files.

This module checks a file's structure (tables, known keys); every value is
checked by its rule in :mod:`continuum.validation`, the rules the live
changes of a Simulation use too. Every problem is reported as a
:class:`ScenarioError` (a ValueError) whose text is one line
``<file>: <key>: <problem>``, the key dotted as in the file
(``estimator.R``, ``obstacles[1].velocity``; obstacles count from 0).

Only a regular file of at most :data:`MAX_FILE_BYTES` is read (a FIFO or a
device is refused without reading from it); the text is UTF-8, a byte-order
mark allowed; integers must fit TOML's 64 bits and arrays and tables nest at
most :data:`MAX_NESTING` deep.

Layout (all tables optional)::

    name, description, duration, dt, seed, planner        top level
    [robot]      d, radius, q0, q_min, q_max, speed_max, process_sigma
    [[robot.segments]]  d, q0, q_min, q_max (one block per segment, base first)
    [estimator]  Q, R, P0 (number times I, or a matrix), x0 ("random" or 3N numbers), iterations
    [sensor]     sigma, dropout, points
    [field]      c, eta, rho0, psp
    [safety]     the fields of SafetyParams (the safe planner's settings)
    [target]     position = [x, y, z]  or  [target.circle] center, radius, period
    [[obstacles]] radius, position, velocity  or  radius, waypoints = [[t, x, y, z], ...]

An arm of N segments: without ``[[robot.segments]]`` it is one segment made of
``[robot] d, q0, q_min, q_max`` (N = 1, as the paper's); with 1 to
:data:`~continuum.validation.MAX_SEGMENTS` blocks each block is a segment and
those four keys of ``[robot]`` are refused. ``[sensor] points`` are the xi in
[0, N] of the trackers (default every segment's end, 1, 2, ..., N; M of
them). Sizes follow: ``x0`` has 3N entries, ``Q`` and ``P0`` are 3N x 3N, ``R``
is 3M x 3M, ``psp`` lies in (0, N] and defaults to the paper's three per
segment (:func:`~continuum.params.default_psp`).
"""

from __future__ import annotations

import codecs
import contextlib
import dataclasses
import difflib
import errno
import json
import math
import os
import stat
import sys
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Optional, Tuple, Union

from . import validation
from .params import (
    PAPER_TABLE_I,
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
)
from .validation import COVARIANCE_RANGE, MAX_OBSTACLES, MAX_SEGMENTS, MAX_STEPS, ParameterError, Sizes

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "ScenarioError",
    "BUILTIN_NAMES",
    "MAX_STEPS",
    "MAX_FILE_BYTES",
    "MAX_NESTING",
    "MAX_KEY_CHARS",
    "MAX_OBSTACLES",
    "MAX_SEGMENTS",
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

#: The built-in scenarios, in the order of the paper's figures (Fig. 5, 6, 7, 8a, 8b).
#: The paper's scenarios, in the order of its figures (Fig. 5, 6, 7, 8a, 8b); listed first.
PAPER_SCENARIOS: Tuple[str, ...] = ("zero-input", "circle", "obstacle-tip", "obstacle-mid-x", "obstacle-mid-y")


def _discover_builtins() -> Tuple[str, ...]:
    """Every ``builtin_scenarios/*.toml`` of the package, by stem: the paper's
    first (in figure order), then the others alphabetically. A new built-in is
    one file in that folder."""
    folder = resources.files("continuum").joinpath("builtin_scenarios")
    stems = {entry.name[: -len(".toml")] for entry in folder.iterdir() if entry.name.endswith(".toml")}
    return tuple(n for n in PAPER_SCENARIOS if n in stems) + tuple(sorted(stems - set(PAPER_SCENARIOS)))


#: The built-in scenarios (package data, discovered at import).
BUILTIN_NAMES: Tuple[str, ...] = _discover_builtins()

#: Largest scenario file read, bytes (1 MiB; a scenario is a few hundred bytes).
MAX_FILE_BYTES = 1 << 20

#: Deepest nesting of arrays and tables a scenario file may have (waypoints
#: inside [[obstacles]] need 4).
MAX_NESTING = 32

#: Longest key a scenario file may have, characters (the longest real one has 13).
MAX_KEY_CHARS = 64

#: Parts of a dotted key a reader's message names (``obstacles[0].waypoints[1][3]``
#: has 5); a deeper key is named by its first parts.
NAMED_PARTS = 6

#: TOML's integer range (64-bit signed).
INT64_MIN, INT64_MAX = -(1 << 63), (1 << 63) - 1

_TOP_KEYS = (
    "name",
    "description",
    "duration",
    "dt",
    "seed",
    "planner",
    "robot",
    "estimator",
    "sensor",
    "field",
    "safety",
    "target",
    "obstacles",
)
_TABLES = ("robot", "estimator", "sensor", "field", "safety", "target")


class ScenarioError(ValueError):
    """A scenario that cannot be used (a ValueError). ``str()`` is one line:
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
# the structure of a file; the value rules are those of continuum.validation


_kind = validation.kind_of
_show = validation.show


@contextlib.contextmanager
def _named(src):
    """Re-raise a refused value (ParameterError) as a ScenarioError of ``src``."""
    try:
        yield
    except ParameterError as exc:
        raise ScenarioError(src, exc.key, exc.problem) from None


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


def _closest_hint(value: str, options) -> str:
    close = difflib.get_close_matches(value, options, n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def _parse_record(src, prefix: str, table: Mapping[str, Any], record, sizes: Optional[Sizes] = None):
    """``record`` with the table's values, each checked by its rule
    (continuum.validation, sized for ``sizes``), and the record's cross-field rules."""
    _check_keys(src, prefix, table, [f.name for f in dataclasses.fields(record)])
    with _named(src):
        return validation.check_changes(prefix, record, table, sizes)


# --------------------------------------------------------------------------
# the tables

#: The keys of [robot] that each [[robot.segments]] block gives instead.
_SEGMENT_KEYS = tuple(f.name for f in dataclasses.fields(SegmentParams))


def _parse_robot(src, table) -> RobotParams:
    """[robot], with its [[robot.segments]] blocks if any (then without the
    keys each block gives: d, q0, q_min, q_max)."""
    _check_keys(src, "robot", table, [f.name for f in dataclasses.fields(RobotParams)])
    if "segments" not in table:
        return _parse_record(src, "robot", table, RobotParams())
    for name in _SEGMENT_KEYS:
        if name in table:
            raise ScenarioError(
                src,
                f"robot.{name}",
                "cannot be given together with [[robot.segments]] (each block gives its segment's d, q0, q_min, q_max)",
            )
    blocks = table["segments"]
    if not isinstance(blocks, list) or not all(isinstance(b, dict) for b in blocks):
        got = _kind(blocks)
        if isinstance(blocks, list):
            got += " holding " + _kind(next(b for b in blocks if not isinstance(b, dict)))
        raise ScenarioError(src, "robot.segments", f"must be an array of tables ([[robot.segments]] blocks); got {got}")
    if not 1 <= len(blocks) <= MAX_SEGMENTS:
        raise ScenarioError(
            src, "robot.segments", f"must have 1 to {MAX_SEGMENTS} [[robot.segments]] blocks; got {len(blocks)}"
        )
    segments = tuple(
        _parse_record(src, f"robot.segments[{i}]", block, SegmentParams()) for i, block in enumerate(blocks)
    )
    return _parse_record(src, "robot", dict(table, segments=segments), RobotParams())


def _parse_estimator(src, table, sizes: Sizes) -> EstimatorParams:
    return _parse_record(src, "estimator", table, EstimatorParams(), sizes)


def _parse_sensor(src, table, sizes: Sizes) -> SensorParams:
    return _parse_record(src, "sensor", table, SensorParams(), sizes)


def _parse_field(src, table, sizes: Sizes) -> FieldParams:
    """[field]; without ``psp`` an arm of N > 1 segments gets the paper's
    three PSPs per segment (default_psp)."""
    field = _parse_record(src, "field", table, FieldParams(), sizes)
    if "psp" not in table and sizes.segments > 1:
        field = dataclasses.replace(field, psp=default_psp(sizes.segments))
    return field


def _parse_safety(src, table, sizes: Sizes) -> SafetyParams:
    """SafetyParams fields: those of validation.RULES by their rule, others
    typed by their defaults (so new fields of the safe planner are accepted
    without a change here)."""
    return _parse_record(src, "safety", table, SafetyParams(), sizes)


def _parse_target(src, table) -> Optional[TargetSpec]:
    _check_keys(src, "target", table, ["position", "circle"])
    if "position" in table and "circle" in table:
        raise ScenarioError(src, "target", "give either position or a [target.circle] table, not both")
    if "position" in table:
        with _named(src):
            return TargetSpec(position=validation.check_value("target.position", table["position"]))
    if "circle" in table:
        circle = _table(src, "target.circle", table["circle"])
        return TargetSpec(circle=_parse_record(src, "target.circle", circle, CircleTarget()))
    return None  # an empty [target]: hold the initial tip position


def _parse_obstacle(src, key, table) -> ObstacleSpec:
    table = _table(src, key, table)
    _check_keys(src, key, table, [f.name for f in dataclasses.fields(ObstacleSpec)])
    values = dict(table)
    if "waypoints" in table:
        for other in ("velocity", "position"):
            if other in table:
                raise ScenarioError(
                    src, f"{key}.{other}", "cannot be given together with waypoints (the waypoints define the motion)"
                )
        with _named(src):
            waypoints = validation.check_value(f"{key}.waypoints", table["waypoints"])
        values["waypoints"] = waypoints
        values["position"] = waypoints[0][1:]
    return _parse_record(src, key, values, ObstacleSpec())


def parse_scenario(
    mapping: Mapping[str, Any], source: str = "<scenario>", default_name: Optional[str] = None
) -> Scenario:
    """Validate a TOML mapping (as :func:`tomllib.load` returns it) into a Scenario.

    ``source`` names the file in error messages; ``default_name`` is the
    scenario's name when the mapping has no ``name`` (default ``"custom"``).
    Every value is checked by its rule in :mod:`continuum.validation`.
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
    with _named(src):
        for name in ("name", "description", "duration", "dt", "seed", "planner"):
            if name in mapping:
                values[name] = validation.check_value(name, mapping[name])
    robot = _parse_robot(src, mapping["robot"]) if "robot" in mapping else RobotParams()
    values["robot"] = robot
    n = robot.n_segments
    sensor = _parse_sensor(src, mapping.get("sensor", {}), Sizes(segments=n))
    values["sensor"] = sensor
    sizes = Sizes(segments=n, points=n if sensor.points is None else len(sensor.points))
    parsers = {"estimator": _parse_estimator, "field": _parse_field, "safety": _parse_safety}
    for name, parse in parsers.items():
        values[name] = parse(src, mapping.get(name, {}), sizes)
    if "target" in mapping:
        values["target"] = _parse_target(src, mapping["target"])
    if "obstacles" in mapping:
        obstacles = mapping["obstacles"]
        if not isinstance(obstacles, list):
            raise ScenarioError(
                src, "obstacles", f"must be an array of tables ([[obstacles]] blocks); got {_kind(obstacles)}"
            )
        if len(obstacles) > MAX_OBSTACLES:
            raise ScenarioError(
                src, "obstacles", f"at most {MAX_OBSTACLES} obstacles are allowed; got {len(obstacles)}"
            )
        values["obstacles"] = tuple(_parse_obstacle(src, f"obstacles[{i}]", o) for i, o in enumerate(obstacles))
    with _named(src):  # the rules that join tables: run length, circle period >= dt
        return validation.check_scenario(Scenario(**values))


# --------------------------------------------------------------------------
# files and built-ins


def builtin_names() -> Tuple[str, ...]:
    """Names of the built-in scenarios (in the order of the paper's figures)."""
    return BUILTIN_NAMES


def builtin_path(name: str):
    """The packaged TOML file of a built-in scenario (a Traversable)."""
    if name not in BUILTIN_NAMES:
        raise ScenarioError(name, None, _unknown_name_message(name))
    return resources.files("continuum").joinpath("builtin_scenarios").joinpath(f"{name}.toml")


def _unknown_name_message(name: str) -> str:
    hint = _closest_hint(name, BUILTIN_NAMES)
    builtins = ", ".join(BUILTIN_NAMES)
    return f"no such built-in scenario or file{hint} (built-ins: {builtins}; or give a path to a .toml file)"


def _read_toml(src: str, data: bytes) -> Mapping[str, Any]:
    """The TOML document in ``data`` (UTF-8, an optional byte-order mark),
    checked as a TOML reader must: integers within 64 bits, arrays and
    tables nested at most :data:`MAX_NESTING` deep, keys of at most
    :data:`MAX_KEY_CHARS` characters. Raises ScenarioError."""
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(src, None, f"not UTF-8 text (byte {exc.start})") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(src, None, f"invalid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses once per level of arrays and inline tables
        raise ScenarioError(src, None, _TOO_DEEP) from None
    except ValueError as exc:  # TOMLDecodeError is caught above
        if "integer string conversion" not in str(exc):  # Python's limit on the digits of an int
            raise ScenarioError(src, None, "invalid TOML: a value that cannot be read") from None
        raise ScenarioError(src, None, f"invalid TOML: an integer with too many digits; {_INT64_RANGE}") from None
    _check_document(src, document)
    return document


_TOO_DEEP = f"arrays or tables nested more than {MAX_NESTING} levels deep"
_INT64_RANGE = f"TOML integers are 64-bit, from {INT64_MIN} to {INT64_MAX}"


def _dotted(parent: str, name) -> str:
    """The key of a child value as messages write it: ``robot.d``, ``obstacles[1]``."""
    if isinstance(name, int):
        return f"{parent}[{name}]"
    return f"{parent}.{name}" if parent else str(name)


def _check_document(src: str, document: Mapping[str, Any]) -> None:
    """Every integer within TOML's 64 bits, no value nested deeper than
    MAX_NESTING, no key longer than MAX_KEY_CHARS (so that messages stay
    short). Iterative: a deep document must not exhaust the stack. A message
    names at most the first NAMED_PARTS parts of a key."""
    stack = [("", 0, document, 0)]  # (key as named, its parts, value, depth)
    while stack:
        key, parts, value, depth = stack.pop()
        if isinstance(value, int) and not isinstance(value, bool):
            if not INT64_MIN <= value <= INT64_MAX:
                raise ScenarioError(src, key or None, f"integer out of range; {_INT64_RANGE}")
        elif isinstance(value, (dict, list)):
            if depth > MAX_NESTING:
                raise ScenarioError(src, key or None, _TOO_DEEP)
            if isinstance(value, dict):
                for name in value:
                    if len(name) > MAX_KEY_CHARS:
                        raise ScenarioError(
                            src, key or None, f"a key of {len(name)} characters; keys have at most {MAX_KEY_CHARS}"
                        )
            items = value.items() if isinstance(value, dict) else enumerate(value)
            for name, child in reversed(list(items)):
                named = (_dotted(key, name), parts + 1) if parts < NAMED_PARTS else (key, parts)
                stack.append((*named, child, depth + 1))


def _read_regular_file(src: str, path: Path) -> bytes:
    """The bytes of ``path`` if it is a regular file of at most
    :data:`MAX_FILE_BYTES`. A FIFO, device, socket or directory is refused
    without reading from it: the file is opened non-blocking (a FIFO without a
    writer does not block the open) and checked with fstat before any read.
    Raises ScenarioError (messages say what is wrong, never more)."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise ScenarioError(src, None, "no such file") from None
    except IsADirectoryError:
        raise ScenarioError(src, None, "is a directory, not a scenario file") from None
    except PermissionError:
        raise ScenarioError(src, None, "cannot read: permission denied") from None
    except ValueError:  # a NUL byte in the path
        raise ScenarioError(src, None, "not a valid file name") from None
    except OSError as exc:
        if exc.errno == errno.ENXIO:  # a socket, or a device without its driver
            raise ScenarioError(src, None, "not a regular file; a scenario must be a regular file") from None
        raise ScenarioError(src, None, f"cannot read: {exc.strerror or type(exc).__name__}") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise ScenarioError(src, None, "is a directory, not a scenario file")
        if not stat.S_ISREG(info.st_mode):
            raise ScenarioError(
                src, None, f"not a regular file ({_file_kind(info.st_mode)}); a scenario must be a regular file"
            )
        if info.st_size > MAX_FILE_BYTES:
            raise ScenarioError(src, None, _too_large(f"{info.st_size} bytes"))
        chunks, size = [], 0
        while size <= MAX_FILE_BYTES:  # at most MAX_FILE_BYTES + 1 bytes, whatever st_size says
            chunk = os.read(fd, MAX_FILE_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > MAX_FILE_BYTES:
            raise ScenarioError(src, None, _too_large(f"more than {MAX_FILE_BYTES} bytes"))
        return b"".join(chunks)
    except OSError as exc:
        raise ScenarioError(src, None, f"cannot read: {exc.strerror or type(exc).__name__}") from None
    finally:
        os.close(fd)


def _file_kind(mode: int) -> str:
    """What a non-regular file is, for messages."""
    for test, kind in (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return kind
    return "a special file"


def _too_large(size: str) -> str:
    return f"too large: {size}; a scenario file may be at most {MAX_FILE_BYTES} bytes (1 MiB)"


def _looks_like_path(text: str) -> bool:
    return text.endswith(".toml") or "/" in text or "\\" in text or Path(text).is_file()


def load_scenario(name_or_path: Union[str, Path]) -> Scenario:
    """A built-in scenario by name, or a TOML file by path, validated.

    A bare name that is a built-in wins over a file of that name in the
    working directory (give ``./name`` for the file). A file without ``name``
    is named after its stem. Only a regular file of at most
    :data:`MAX_FILE_BYTES` is read (UTF-8, a byte-order mark allowed).
    Raises :class:`ScenarioError`.
    """
    if isinstance(name_or_path, str) and name_or_path in BUILTIN_NAMES:
        ref = builtin_path(name_or_path)
        return parse_scenario(_read_toml(str(ref), ref.read_bytes()), str(ref), name_or_path)
    text = str(name_or_path)
    if not isinstance(name_or_path, Path) and not _looks_like_path(text):
        raise ScenarioError(text, None, _unknown_name_message(text))
    path = Path(text)
    data = _read_regular_file(text, path)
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
    purpose, as printed.)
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


def with_overrides(
    scenario: Scenario,
    source: str,
    *,
    seed: Optional[int] = None,
    planner: Optional[str] = None,
    duration: Optional[float] = None,
) -> Scenario:
    """Command-line overrides, validated like the file's keys (the key named in
    an error is the flag: ``--seed``, ``--planner``, ``--duration``)."""
    changes: dict = {}
    for flag, name, value in (
        ("--seed", "seed", seed),
        ("--planner", "planner", planner),
        ("--duration", "duration", duration),
    ):
        if value is not None:
            try:
                changes[name] = validation.check_value(name, value)
            except ParameterError as exc:
                raise ScenarioError(source, flag, exc.problem) from None
    result = dataclasses.replace(scenario, **changes)
    with _named(source):
        validation.check_run_length(result.duration, result.dt, "--duration" if duration is not None else "duration")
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


def _toml_table(header: str, record, skip: Tuple[str, ...] = (), array: bool = False) -> list:
    """The lines of a ``[header]`` table (``[[header]]`` with ``array``) of
    ``record``'s fields but ``skip``."""
    lines = [f"\n[[{header}]]" if array else f"\n[{header}]"]
    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        if value is not None and f.name not in skip:  # TOML has no null: an unset optional keeps its default
            lines.append(f"{f.name} = {_toml_value(value)}")
    return lines


def _toml_robot(robot: RobotParams) -> list:
    """[robot] and, for an arm given by segments, its [[robot.segments]]
    blocks (then without [robot] d, q0, q_min, q_max, which are not used)."""
    if not robot.segments:
        return _toml_table("robot", robot, skip=("segments",))
    lines = _toml_table("robot", robot, skip=("segments",) + _SEGMENT_KEYS)
    for segment in robot.segments:
        lines += _toml_table("robot.segments", segment, array=True)
    return lines


def dump_scenario(scenario: Scenario) -> str:
    """A complete TOML file for ``scenario``; ``parse_scenario`` of it gives
    the same Scenario back (floats are written with repr, exactly). An arm
    given by ``robot.segments`` is written as [[robot.segments]] blocks,
    without the [robot] d, q0, q_min, q_max it does not use (those are read
    back as their defaults)."""
    lines = [
        f"{k} = {_toml_value(getattr(scenario, k))}"
        for k in ("name", "description", "duration", "dt", "seed", "planner")
    ]
    lines += _toml_robot(scenario.robot)
    for name in ("estimator", "sensor", "field", "safety"):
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
