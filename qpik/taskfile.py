"""Task files (``tasks/*.toml``): a whole scenario — robot, dt, W, limits, solver,
method, and priority levels with their tasks, targets and trajectories.

Every problem is reported as :class:`qpik.TaskFileError` naming the file, the key path
(e.g. ``levels[1].tasks[0].frame``) and what was expected. See the README for the
format and ``tasks/elbow_swing.toml`` for a complete example.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .controller import Controller
from .engine import ENGINES
from .errors import FrameNotFoundError, ObstacleError, QpikError, TaskFileError
from .hierarchy import METHODS
from .obstacle import Carried, Obstacle
from .robot import Robot, load_robot
from .support import SupportPolygon
from .tasks.base import Task
from .tasks.registry import Choice, UnknownTaskTypeError, file_types, task_type
from .trajectory import Circle, Line, Offset, Sine, Trajectory

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_NUM = (int, float)
#: The longest run a task file may ask for, in control steps.
MAX_STEPS = 1e9
#: gain·dt above this and the discrete loop e ← (1 − gain·dt)·e diverges.
MAX_GAIN_DT = 2.0
_TOP = {"description": str, "robot": str, "dt": _NUM, "duration": _NUM, "method": str,
        "solver": str, "engine": str, "q0": list, "weights": dict, "limits": dict,
        "levels": list, "obstacles": list, "collisions": dict, "support": dict,
        "carried": list}
_SUPPORT = {"frames": list, "half_size": list, "margin": _NUM, "gain": _NUM, "priority": int}
_OBSTACLE = {"name": str, "shape": str, "size": (list, *_NUM), "position": list,
             "rpy_deg": list, "velocity": list, "mesh": str}
_CARRIED = {"name": str, "shape": str, "size": (list, *_NUM), "frame": str, "task": str,
            "position": list, "rpy_deg": list}
_COLLISIONS = {"self": bool, "d_i": _NUM, "d_s": _NUM, "xi": _NUM, "priority": int,
               "pairs": list, "exclude": list}
_LIMITS = {"enabled": bool, "gain": _NUM, "margin": _NUM, "accel_max": list}
_WEIGHTS = {"diagonal": list, "full": list}
_TASK_COMMON = {"type": str, "name": str, "gain": _NUM, "weight": _NUM, "trajectory": dict,
                "kp": _NUM, "kd": _NUM}
_TRAJ = {
    "hold": {},
    "offset": {"components": list, "values": list},
    "line": {"components": list, "delta": list, "duration": _NUM},
    "circle": {"components": list, "radius": _NUM, "period": _NUM, "ramp": _NUM},
    "sine": {"component": int, "amplitude": _NUM, "amplitude_deg": _NUM, "period": _NUM},
}


def _tname(t: Any) -> str:
    if isinstance(t, dict):
        return "table"
    if t is _NUM:
        return "number"
    if isinstance(t, tuple):
        return " or ".join(dict.fromkeys(_tname(x) if x is not int and x is not float
                                         else "number" for x in t))
    return t.__name__


@dataclass
class Scenario:
    """A validated task file: build a fresh controller with ``controller()``."""

    path: Path
    description: str
    robot: Robot
    dt: float
    duration: float
    method: str
    solver: str | None
    q0: np.ndarray
    W: np.ndarray | None
    limits: dict[str, Any]
    levels: list[list[dict[str, Any]]] = field(default_factory=list)
    engine: str = "auto"
    #: Each level's ``name`` ("" where the file gives none), the controller's levels: a
    #: closed robot's first is "closures".
    level_names: list[str] = field(default_factory=list)
    #: What a user should hear about the file that is not an error (``qpik run`` prints
    #: each as a warning).
    notes: list[str] = field(default_factory=list)
    #: The ``[[obstacles]]`` and the ``[collisions]`` table's keyword arguments of
    #: :meth:`Controller.add_collision_avoidance` (None: no collision avoidance).
    obstacles: list[Obstacle] = field(default_factory=list)
    collisions: dict[str, Any] | None = None
    #: The ``[support]`` table's keyword arguments of :meth:`Controller.add_support_polygon`.
    support: dict[str, Any] | None = None
    #: The ``[[carried]]`` bodies, drawn where their frames carry them (not avoided).
    carried: list[Carried] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return round(self.duration / self.dt)

    def controller(self, method: str | None = None, solver: str | None = None,
                   engine: str | None = None, level: str = "velocity",
                   torque_limits: bool = True, accel_max: Any = None) -> Controller:
        """The file's controller; ``method``, ``solver`` and ``engine`` in place of the
        file's own where given, at ``level`` ("velocity" or "acceleration", with
        ``torque_limits`` at the acceleration level), ``accel_max`` (rad/s²) in place of
        the file's own."""
        accel = self.limits["accel_max"] if accel_max is None else accel_max
        c = Controller(self.robot, self.dt, self.W, solver or self.solver,
                       limits=self.limits["enabled"], method=method or self.method,
                       limit_gain=self.limits["gain"], margin=self.limits["margin"],
                       engine=engine or self.engine, accel_max=accel,
                       level=level, torque_limits=torque_limits)
        for priority, level in enumerate(self.levels):
            for spec in level:
                c.add_task(make_task(spec), priority, spec.get("weight", 1.0))
        if self.collisions is not None:
            c.add_collision_avoidance(obstacles=self.obstacles, **self.collisions)
        if self.support is not None:
            c.add_support_polygon(**self.support)
        return c


class _Validator:
    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, message: str) -> TaskFileError:
        return TaskFileError(str(self.path), key, message)

    def table(self, value: Any, schema: dict[str, Any], key: str,
              required: tuple[str, ...] = ()) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, f"expected a table, got {type(value).__name__}")
        for k, v in value.items():
            sub = f"{key}.{k}" if key else k
            if k not in schema:
                raise self.fail(sub, f"unknown key; expected one of {sorted(schema)}")
            want = schema[k]
            if isinstance(want, Choice):
                if v not in want:
                    raise self.fail(sub, f"expected {' or '.join(repr(c) for c in want)}, "
                                    f"got {v!r}")
                continue
            if isinstance(want, dict):
                want = dict
            # (a TOML boolean is a Python int: it is a number only where a bool is asked)
            ok = isinstance(v, want) and not (isinstance(v, bool) and bool not in (
                want if isinstance(want, tuple) else (want,)))
            if not ok:
                raise self.fail(sub, f"expected {_tname(want)}, got {type(v).__name__}")
            if isinstance(v, float) and not math.isfinite(v):
                raise self.fail(sub, "must be finite")
        for k in required:
            if k not in value:
                raise self.fail(f"{key}.{k}" if key else k, "missing required key")
        return value

    def numbers(self, value: list, key: str, size: int | None = None) -> np.ndarray:
        if not all(isinstance(v, _NUM) and not isinstance(v, bool) for v in value):
            raise self.fail(key, "expected a list of numbers")
        a = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(a)):
            raise self.fail(key, "numbers must be finite")
        if size is not None and a.size != size:
            raise self.fail(key, f"expected {size} numbers, got {a.size}")
        return a

    def positive(self, value: Any, key: str) -> float:
        if not value > 0:
            raise self.fail(key, f"must be > 0, got {value}")
        return float(value)


def shipped_task_files() -> dict[str, Path]:
    """The task files shipped with qpik: name (the file's stem) -> path."""
    from .paths import data_dir

    return {p.stem: p for p in sorted(data_dir("tasks").glob("*.toml"))}


def describe_task_file(path: Path) -> str:
    """A task file's one-line ``description`` (empty if it has none or does not parse)."""
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return ""
    d = raw.get("description", "")
    return d if isinstance(d, str) else ""


def find_task_file(name_or_path: str | Path) -> Path:
    """An existing file as given, else the shipped task file of that name (with or
    without ``.toml``): ``qpik run elbow_swing`` works from any folder."""
    path = Path(name_or_path)
    if path.exists() or path.parent != Path("."):
        return path
    shipped = shipped_task_files()
    stem = path.stem if path.suffix == ".toml" else path.name
    if stem in shipped:
        return shipped[stem]
    import difflib

    close = difflib.get_close_matches(stem, list(shipped), n=3, cutoff=0.5)
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    raise TaskFileError(str(path), "", f"file does not exist, nor is it a shipped task "
                        f"file ({', '.join(shipped)}: see `qpik tasks`){hint}")


def load_task_file(path: str | Path) -> Scenario:
    """Read and validate a task file (a path, or the name of a shipped one: see
    :func:`shipped_task_files`); raises TaskFileError naming file and key."""
    path = find_task_file(path)
    v = _Validator(path)
    try:
        # utf-8-sig: a byte-order mark (some editors write one) is not TOML, but harmless
        raw = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except RecursionError:
        raise TaskFileError(str(path), "", "not valid TOML: arrays or tables nested too "
                            "deeply for the parser") from None
    except FileNotFoundError:
        raise TaskFileError(str(path), "", "file does not exist") from None
    except IsADirectoryError:
        raise TaskFileError(str(path), "", "is a directory, not a task file") from None
    except UnicodeDecodeError:
        raise TaskFileError(str(path), "", "is not a UTF-8 text (TOML) file") from None
    except OSError as exc:
        raise TaskFileError(str(path), "", f"cannot be read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise TaskFileError(str(path), "", f"not valid TOML: {exc}") from None
    v.table(raw, _TOP, "", ("robot", "dt", "duration", "levels"))
    dt = v.positive(raw["dt"], "dt")
    duration = v.positive(raw["duration"], "duration")
    steps = duration / dt
    if not steps >= 1:
        raise v.fail("duration", f"{duration} s is shorter than one control period "
                     f"(dt = {dt} s): the run would have no step")
    if not steps <= MAX_STEPS:
        raise v.fail("dt", f"duration / dt = {steps:.3g} steps; at most {MAX_STEPS:.0e} "
                     "(is dt in seconds?)")
    method = raw.get("method", "qp")
    if method not in METHODS:
        raise v.fail("method", f"expected one of {list(METHODS)}, got {method!r}")
    engine = raw.get("engine", "auto")
    if engine not in ENGINES:
        raise v.fail("engine", f"expected one of {list(ENGINES)}, got {engine!r}")
    solver = raw.get("solver")
    if solver is not None:
        from .backends import available_solvers

        if solver not in available_solvers():
            raise v.fail("solver", f"expected one of {available_solvers()}, got {solver!r}")
    robot = _load_robot(v, raw["robot"], path)
    q0 = robot.home.copy() if "q0" not in raw else v.numbers(raw["q0"], "q0", robot.nq)
    try:
        robot.check_q(q0, "q0")
    except ValueError as exc:
        raise v.fail("q0", str(exc)) from None
    W = _weights(v, raw.get("weights"), robot.nv)
    lim = v.table(raw.get("limits", {}), _LIMITS, "limits")
    limits = {"enabled": lim.get("enabled", True), "gain": float(lim.get("gain", 0.5)),
              "margin": float(lim.get("margin", 0.0)), "accel_max": None}
    if "accel_max" in lim:
        acc = v.numbers(lim["accel_max"], "limits.accel_max", robot.nv)
        if np.any(acc <= 0):
            raise v.fail("limits.accel_max", f"must be positive (rad/s²), got {acc.tolist()}")
        limits["accel_max"] = acc
    if not 0 < limits["gain"] <= 1:
        raise v.fail("limits.gain", f"must be in (0, 1], got {limits['gain']}")
    if limits["margin"] < 0:
        raise v.fail("limits.margin", "must be >= 0")
    half = (robot.tangent_q_max - robot.tangent_q_min) / 2
    if np.any(limits["margin"] >= half):
        j = int(np.argmin(half))
        raise v.fail("limits.margin", f"{limits['margin']} must be below half of every "
                     f"joint's range; {robot.velocity_names[j]} spans only "
                     f"{2 * half[j]:.4g}")
    notes = []
    qt = q0[robot.tangent_index]
    outside = [robot.velocity_names[i] for i in robot.limited
               if not robot.tangent_q_min[i] <= qt[i] <= robot.tangent_q_max[i]]
    if outside:
        notes.append(f"{path}: q0 is outside the joint limits of {', '.join(outside)}: the "
                     "limit bounds bring it back inside, at the speed limit_gain allows")
    levels = _levels(v, raw["levels"], robot)
    notes += _far_trajectories(v, levels, robot, duration, path)
    for level in levels:
        for spec in level:
            if spec["gain"] * dt > MAX_GAIN_DT:
                raise v.fail(f"{spec['key']}.gain", f"gain·dt = {spec['gain'] * dt:.3g} > "
                             f"{MAX_GAIN_DT:g}: each step would more than undo the error "
                             "and the loop diverge; at most {:.4g} at dt = {} s".format(
                                 MAX_GAIN_DT / dt, dt))
    obstacles, collisions = _collisions(v, raw, robot, dt, method, len(levels))
    support = _support(v, raw, robot, dt, method, len(levels), q0)
    carried = _carried(v, raw, robot, levels)
    # (a closed robot's controller holds its loop closures as a level above the file's)
    names = ["closures"] * bool(robot.closures) + [lv.get("name", "") for lv in raw["levels"]]
    scenario = Scenario(path, raw.get("description", ""), robot, dt, duration, method, solver,
                        q0, W, limits, levels, engine, names, notes, obstacles, collisions,
                        support, carried)
    for level in levels:  # binding resolves every frame and size against the robot
        for spec in level:
            try:
                make_task(spec).bind(robot)
            except FrameNotFoundError as exc:
                which = "root" if exc.frame == spec.get("root") else "frame"
                raise v.fail(f"{spec['key']}.{which}", str(exc)) from None
            except (QpikError, ValueError) as exc:
                raise v.fail(spec["key"], str(exc)) from None
    return scenario


def _far_trajectories(v: _Validator, levels: list[list[dict[str, Any]]], robot: Robot,
                      duration: float, path: Path) -> list[str]:
    """Notes for position paths that leave the robot's workspace by far (a radius of
    1e9 is valid TOML and a finite number, but surely not what the user meant); an error
    for a path whose target overflows (a radius of 1e308: 2r is infinite)."""
    notes = []
    times = np.linspace(0.0, duration, 401)
    for level in levels:
        for spec in level:
            traj = spec.get("trajectory")
            if spec["type"] not in ("pose", "position") or traj is None:
                continue
            with np.errstate(over="ignore", invalid="ignore"):
                path_points = np.array([traj(t)[0][:3] for t in times])
                extent = float(np.max(np.abs(path_points)))  # along one axis: no overflow
            if not np.isfinite(extent):
                raise v.fail(f"{spec['key']}.trajectory", "the target's path overflows "
                             "(its size is too large to compute with): give it in metres")
            if extent > 2 * robot.reach and robot.base == "fixed":
                notes.append(f"{path}: {spec['key']}.trajectory moves the target {extent:.3g}"
                             f" m along an axis from its start, more than twice {robot.name}'s"
                             f" reach ({robot.reach:.3g} m): the task cannot be met and will "
                             "stall")
    return notes


def _carried(v: _Validator, raw: dict[str, Any], robot: Robot,
             levels: list[list[dict[str, Any]]]) -> list[Carried]:
    """``[[carried]]``: bodies drawn at robot frames or at grasps' objects, validated by
    building them."""
    grasps = {spec.get("name", spec["type"]) for level in levels for spec in level
              if spec["type"] == "grasp"}
    out: list[Carried] = []
    for i, item in enumerate(raw.get("carried", [])):
        key = f"carried[{i}]"
        v.table(item, _CARRIED, key, ("name", "shape", "size"))
        spec = dict(item)
        if isinstance(spec["size"], _NUM):  # a sphere's radius as a bare number
            spec["size"] = [spec["size"]]
        for k in ("size", "position", "rpy_deg"):
            if k in spec:
                v.numbers(spec[k], f"{key}.{k}")
        if "frame" in spec:
            try:
                robot.frame_id(spec["frame"])
            except FrameNotFoundError as exc:
                raise v.fail(f"{key}.frame", str(exc)) from None
        if "task" in spec and spec["task"] not in grasps:
            raise v.fail(f"{key}.task", f"expected the name of a grasp task of the file "
                         f"({sorted(grasps) or 'it has none'}), got {spec['task']!r}")
        if spec["shape"] not in ("sphere", "box", "capsule"):
            raise v.fail(f"{key}.shape", f"expected 'sphere', 'box' or 'capsule', got "
                         f"{spec['shape']!r}")
        try:
            out.append(Carried(**spec))
        except ObstacleError as exc:
            raise v.fail(key, str(exc)) from None
    return out


def _collisions(v: _Validator, raw: dict[str, Any], robot: Robot, dt: float, method: str,
                n_levels: int) -> tuple[list[Obstacle], dict[str, Any] | None]:
    """``[[obstacles]]`` and ``[collisions]``: validated by building them once."""
    obstacles = []
    items = raw.get("obstacles", [])
    for i, item in enumerate(items):
        key = f"obstacles[{i}]"
        v.table(item, _OBSTACLE, key, ("name", "shape"))
        spec = dict(item)
        if isinstance(spec.get("size"), _NUM):  # a sphere's radius as a bare number
            spec["size"] = [spec["size"]]
        for k in ("size", "position", "rpy_deg", "velocity"):
            if k in spec:
                v.numbers(spec[k], f"{key}.{k}")
        if "mesh" in spec and not Path(spec["mesh"]).is_absolute():
            spec["mesh"] = str((v.path.parent / spec["mesh"]).resolve())
        try:
            obstacles.append(Obstacle(**spec))
        except ObstacleError as exc:
            raise v.fail(key, str(exc)) from None
    if "collisions" not in raw:
        if obstacles:
            raise v.fail("collisions", "[[obstacles]] are given but no [collisions] table "
                         "says how to keep away from them (self, d_i, d_s, xi, priority)")
        return obstacles, None
    table = v.table(raw["collisions"], _COLLISIONS, "collisions")
    if method != "qp":
        raise v.fail("collisions", f"collision avoidance is an inequality: method = "
                     f"{method!r} has none; use method = \"qp\"")
    kw: dict[str, Any] = {"self_collision": table.get("self", True)}
    for k in ("d_i", "d_s", "xi"):
        if k in table:
            kw[k] = float(table[k])
    if "priority" in table:
        kw["priority"] = _row_priority(v, table["priority"], "collisions", n_levels)
    for k in ("pairs", "exclude"):
        if k in table:
            kw[k] = table[k]
    try:
        from .collision import CollisionAvoidance

        CollisionAvoidance(robot, dt, obstacles, **kw)
    except ObstacleError as exc:
        raise v.fail("collisions", str(exc)) from None
    return obstacles, kw


def _row_priority(v: _Validator, value: int, table: str, n_levels: int) -> int:
    """An inequality group's ``priority``: a level's index (the rows hold above it)."""
    if not 0 <= value <= n_levels:
        raise v.fail(f"{table}.priority", f"expected an integer in 0..{n_levels} (a "
                     "level's index: the rows hold above that level's tasks)")
    return value


def _support(v: _Validator, raw: dict[str, Any], robot: Robot, dt: float, method: str,
             n_levels: int, q0: np.ndarray) -> dict[str, Any] | None:
    """``[support]``: the support polygon's keyword arguments, validated by building it."""
    if "support" not in raw:
        return None
    table = v.table(raw["support"], _SUPPORT, "support", ("frames",))
    if method != "qp":
        raise v.fail("support", f"the support polygon is an inequality: method = {method!r} "
                     "has none; use method = \"qp\"")
    if not all(isinstance(f, str) for f in table["frames"]) or not table["frames"]:
        raise v.fail("support.frames", "expected a list of contact frame names")
    kw: dict[str, Any] = {"frames": list(table["frames"])}
    if "half_size" in table:
        kw["half_size"] = v.numbers(table["half_size"], "support.half_size", 2)
    for k in ("margin", "gain"):
        if k in table:
            kw[k] = float(table[k])
    if "priority" in table:
        kw["priority"] = _row_priority(v, table["priority"], "support", n_levels)
    try:
        polygon = SupportPolygon(robot, dt, **kw)
        robot.update(q0)  # the contacts' soles where the run starts
        polygon.resolve()
    except FrameNotFoundError as exc:
        raise v.fail("support.frames", str(exc)) from None
    except (QpikError, ValueError) as exc:
        raise v.fail("support", str(exc)) from None
    return kw


def _load_robot(v: _Validator, name: str, path: Path) -> Robot:
    candidate = (path.parent / name)
    target = str(candidate) if candidate.suffix == ".toml" and candidate.exists() else name
    try:
        return load_robot(target)
    except QpikError as exc:
        raise v.fail("robot", str(exc)) from None


def _weights(v: _Validator, value: Any, n: int) -> np.ndarray | None:
    if value is None:
        return None
    w = v.table(value, _WEIGHTS, "weights")
    if len(w) != 1:
        raise v.fail("weights", "give exactly one of 'diagonal' or 'full'")
    if "diagonal" in w:
        d = v.numbers(w["diagonal"], "weights.diagonal", n)
        if np.any(d <= 0):
            raise v.fail("weights.diagonal", "entries must be > 0 (W positive definite)")
        return d
    rows = w["full"]
    if len(rows) != n or not all(isinstance(r, list) for r in rows):
        raise v.fail("weights.full", f"expected {n} rows of {n} numbers")
    M = np.vstack([v.numbers(r, f"weights.full[{i}]", n) for i, r in enumerate(rows)])
    from . import checks

    try:
        return checks.weight(M, n)
    except ValueError as exc:
        raise v.fail("weights.full", str(exc)) from None


def _levels(v: _Validator, value: list, robot: Robot) -> list[list[dict[str, Any]]]:
    if not value:
        raise v.fail("levels", "expected at least one level")
    out = []
    for i, level in enumerate(value):
        key = f"levels[{i}]"
        v.table(level, {"tasks": list, "name": str}, key, ("tasks",))
        if "name" in level:
            earlier = [j for j in range(i) if value[j].get("name") == level["name"]]
            if earlier:
                raise v.fail(f"{key}.name", f"{level['name']!r} is already the name of "
                             f"levels[{earlier[0]}]")
        if not level["tasks"]:
            raise v.fail(f"{key}.tasks", "expected at least one task")
        out.append([_task_spec(v, t, f"{key}.tasks[{j}]", robot)
                    for j, t in enumerate(level["tasks"])])
    _name_tasks(v, out, [lv.get("name", "") for lv in value])
    return out


def _name_tasks(v: _Validator, levels: list[list[dict[str, Any]]], names: list[str]) -> None:
    """Give every task a unique name: its own ``name``, else its level's (with the type
    when the level has several tasks), else its type; a repeat gets "_2", "_3", ..."""
    seen: dict[str, str] = {}
    for level in levels:
        for spec in level:
            if "name" in spec:
                if spec["name"] in seen:
                    raise v.fail(f"{spec['key']}.name", f"{spec['name']!r} is already the "
                                 f"name of {seen[spec['name']]}")
                seen[spec["name"]] = spec["key"]
    for i, level in enumerate(levels):
        for spec in level:
            if "name" in spec:
                continue
            base = (names[i] if len(level) == 1 else f"{names[i]}.{spec['type']}") \
                if names[i] else spec["type"]
            name, k = base, 1
            while name in seen:
                k += 1
                name = f"{base}_{k}"
            spec["name"] = name
            seen[name] = spec["key"]

def _task_spec(v: _Validator, t: Any, key: str, robot: Robot) -> dict[str, Any]:
    """A task's table checked against its type's declaration (:mod:`qpik.tasks.registry`):
    the keys it takes and their types, its size; the values read (a target as an SE3)."""
    if not isinstance(t, dict):
        raise v.fail(key, "expected a table")
    kind = t.get("type")
    types = file_types()
    if not isinstance(kind, str) or kind not in types:
        raise v.fail(f"{key}.type", f"expected one of {sorted(types)}, got {kind!r}")
    cls = types[kind]
    keys = cls.file_keys
    v.table(t, {**_TASK_COMMON, **keys}, key, ("type", *cls.file_required))
    spec: dict[str, Any] = {"type": kind, "key": key, "gain": float(t.get("gain", 1.0))}
    if "name" in t:
        if not t["name"].strip():
            raise v.fail(f"{key}.name", "must not be empty")
        spec["name"] = t["name"]
    if spec["gain"] < 0:
        raise v.fail(f"{key}.gain", "must be >= 0")
    if "weight" in t:
        spec["weight"] = v.positive(t["weight"], f"{key}.weight")
    for k in ("kp", "kd"):  # the acceleration level's gains (qpik sim --mode acceleration)
        if k in t:
            spec[k] = _non_negative(v, t[k], f"{key}.{k}")
    full = cls.file_dim(robot, t)
    for k in keys:
        if k in t:
            spec[k] = _value(v, kind, keys[k], k, t[k], f"{key}.{k}", robot, full)
    if "trajectory" in t:
        spec["trajectory"] = _trajectory(v, t["trajectory"], f"{key}.trajectory",
                                         cls.file_reference_dim(robot, t))
    return spec


def _value(v: _Validator, kind: str, want: Any, k: str, value: Any, key: str, robot: Robot,
           full: int) -> Any:
    """A type's key read by its meaning: a mask of the task's components, a target table
    (an SE3), a configuration (q_ref), numbers; anything else as the file gives it."""
    if k == "mask":
        m = v.numbers(value, key)
        if m.size == 0 or np.any(m != np.round(m)) or np.any(m < 0) or np.any(m >= full) \
                or len(set(m.tolist())) != m.size:
            raise v.fail(key, f"expected distinct integers in 0..{full - 1}")
        return [int(c) for c in m]
    if isinstance(want, dict):  # a target: {position, rpy_deg} as an SE3
        if "rpy_deg" in value and "rpy_deg" not in want:
            raise v.fail(f"{key}.rpy_deg", f"a {kind} task has no orientation")
        tgt = v.table(value, want, key)
        import pinocchio as pin

        p = v.numbers(tgt["position"], f"{key}.position", 3) if "position" in tgt \
            else np.zeros(3)
        rpy = np.radians(v.numbers(tgt["rpy_deg"], f"{key}.rpy_deg", 3)) \
            if "rpy_deg" in tgt else np.zeros(3)
        return pin.SE3(pin.rpy.rpyToMatrix(*rpy), p)
    if k == "q_ref":
        q = v.numbers(value, key, robot.nq)
        try:
            robot.check_q(q, "q_ref")
        except ValueError as exc:
            raise v.fail(key, str(exc)) from None
        return q
    if isinstance(value, list) and all(isinstance(x, _NUM) and not isinstance(x, bool)
                                       for x in value):
        return v.numbers(value, key)
    return value


def _trajectory(v: _Validator, t: dict, key: str, full: int) -> Trajectory:
    if not isinstance(t, dict):
        raise v.fail(key, "expected a table")
    kind = t.get("type")
    if not isinstance(kind, str) or kind not in _TRAJ:
        raise v.fail(f"{key}.type", f"expected one of {sorted(_TRAJ)}, got {kind!r}")
    v.table(t, {"type": str, **_TRAJ[kind]}, key, ("type",))

    def comps(name: str, n: int | None = None) -> list[int]:
        if name not in t:
            raise v.fail(f"{key}.{name}", "missing required key")
        c = v.numbers(t[name], f"{key}.{name}", n)
        if np.any(c != np.round(c)) or np.any(c < 0) or np.any(c >= full):
            raise v.fail(f"{key}.{name}", f"expected integers in 0..{full - 1}")
        return [int(x) for x in c]

    def need(name: str) -> Any:
        if name not in t:
            raise v.fail(f"{key}.{name}", "missing required key")
        return t[name]

    if kind == "hold":
        traj: Trajectory = Trajectory()
    elif kind == "offset":
        c = comps("components")
        traj = Offset(values=list(v.numbers(need("values"), f"{key}.values", len(c))), comps=c)
    elif kind == "line":
        c = comps("components")
        traj = Line(delta=list(v.numbers(need("delta"), f"{key}.delta", len(c))), comps=c,
                    duration=v.positive(need("duration"), f"{key}.duration"))
    elif kind == "circle":
        traj = Circle(radius=v.positive(need("radius"), f"{key}.radius"),
                      comps=tuple(comps("components", 2)),
                      period=v.positive(need("period"), f"{key}.period"),
                      ramp=_non_negative(v, t.get("ramp", 0.0), f"{key}.ramp"))
    else:
        if ("amplitude" in t) == ("amplitude_deg" in t):
            raise v.fail(f"{key}.amplitude", "give exactly one of amplitude, amplitude_deg")
        amp = float(t["amplitude"]) if "amplitude" in t else math.radians(t["amplitude_deg"])
        c = int(need("component"))
        if not 0 <= c < full:
            raise v.fail(f"{key}.component", f"expected an integer in 0..{full - 1}")
        traj = Sine(amplitude=amp, component=c,
                    period=v.positive(need("period"), f"{key}.period"))
    traj.resize(full)
    return traj


def _non_negative(v: _Validator, value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, _NUM) or not value >= 0:
        raise v.fail(key, f"must be a number >= 0, got {value!r}")
    return float(value)


def make_task(spec: dict[str, Any]) -> Task:
    """The task of a validated task-file table (:func:`_task_spec`), built by its type's
    ``from_file``."""
    try:
        cls = task_type(spec["type"])
    except UnknownTaskTypeError as exc:
        raise TaskFileError("", spec.get("key", ""), str(exc)) from None
    task = cls.from_file(spec)
    if "trajectory" in spec:
        import copy

        task.follow(copy.deepcopy(spec["trajectory"]))
    if "name" in spec:
        task.name = spec["name"]
    task.kp, task.kd = spec.get("kp"), spec.get("kd")
    return task
