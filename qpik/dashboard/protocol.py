"""The dashboard's WebSocket protocol: commands in, telemetry out (pure functions).

Commands are JSON objects ``{"cmd": NAME, ...}``:

===================  =====================================================  ============
cmd                  fields                                                 range
===================  =====================================================  ============
``pause``            –
``resume``           –
``reset``            –
``set_secondary``    ``value``: swivel angle offset [deg] (srs7) or elbow    see limits
                     offset along y [m] (panda)
``set_offset``       ``axis``: "x" | "y" | "z", ``value``: hand target       ±0.15 m
                     offset [m]
``set_solver``       ``value``: "compiled" (the compiled step) or a name
                     from ``available_solvers()`` (the reference engine
                     with that backend)
``set_method``       ``value``: "qp" | "nullspace" (not with collision
                     avoidance: the null-space method has no inequalities)
``move_obstacle``    ``axis``: "x" | "y" | "z", ``value``: the obstacle's    ±0.5 m
                     offset from where the scenario puts it [m]
===================  =====================================================  ============

Anything else — not JSON, not an object, unknown ``cmd``, missing or extra field,
wrong type, out of range — raises :class:`CommandError` with a message for the page;
the controller is not touched. Telemetry messages are ``{"type": "telemetry", ...}``,
replies ``{"type": "ack" | "error", "message": ...}``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

OFFSET_LIMIT_M = 0.15
OBSTACLE_LIMIT_M = 0.5
SECONDARY_LIMITS = {"swivel": (-90.0, 90.0), "elbow": (-0.3, 0.3)}
METHOD_NAMES = ("qp", "nullspace")
MAX_MESSAGE = 4096
#: Deepest nesting of [ and { a message may have (commands are flat objects).
MAX_DEPTH = 4


class CommandError(ValueError):
    """A command from the page that is rejected (the message is shown on the page)."""


@dataclass(frozen=True)
class Command:
    name: str
    axis: str | None = None
    value: Any = None


_FIELDS = {
    "pause": set(), "resume": set(), "reset": set(),
    "set_secondary": {"value"}, "set_offset": {"axis", "value"},
    "set_solver": {"value"}, "set_method": {"value"}, "move_obstacle": {"axis", "value"},
}


def _number(msg: dict[str, Any], lo: float, hi: float, unit: str) -> float:
    v = msg["value"]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CommandError(f"{msg['cmd']}: value must be a number, got {type(v).__name__}")
    try:
        v = float(v)  # a JSON integer of 400 digits has no float
    except OverflowError:
        raise CommandError(f"{msg['cmd']}: value out of range [{lo}, {hi}] {unit}") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise CommandError(f"{msg['cmd']}: value {v} out of range [{lo}, {hi}] {unit}")
    return float(v)


def parse_command(text: str | bytes, secondary: str | None, solvers: list[str],
                  offset_axes: str = "xyz", obstacle: str | None = None,
                  inequalities: bool = False) -> Command:
    """Validate one message from the page. ``secondary`` is "swivel", "elbow" or None
    (the scenario has no secondary task for the slider); ``offset_axes`` are the axes of
    the hand's target that its task controls ("" without a hand task); ``obstacle`` is
    the obstacle the page moves (None: none); ``inequalities``: the scenario has
    collision avoidance (no null-space method then)."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise CommandError("message is not UTF-8 text") from None
    if len(text) > MAX_MESSAGE:
        raise CommandError(f"message longer than {MAX_MESSAGE} characters")
    depth = _depth(text)
    if depth > MAX_DEPTH:
        raise CommandError(f"message nested {depth} deep; commands are flat objects "
                           f"(at most {MAX_DEPTH} levels)")
    try:
        msg = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CommandError(f"message is not JSON: {exc.msg}") from None
    except (RecursionError, ValueError) as exc:  # the parser's own limits
        raise CommandError(f"message cannot be parsed: {exc}") from None
    if not isinstance(msg, dict):
        raise CommandError(f"message must be a JSON object, got {type(msg).__name__}")
    name = msg.get("cmd")
    if not isinstance(name, str) or name not in _FIELDS:
        raise CommandError(f"unknown command {name!r}; expected one of {sorted(_FIELDS)}")
    fields = set(msg) - {"cmd"}
    if fields != _FIELDS[name]:
        missing, extra = _FIELDS[name] - fields, fields - _FIELDS[name]
        what = "; ".join(x for x in (f"missing {sorted(missing)}" if missing else "",
                                     f"unexpected {sorted(extra)}" if extra else "") if x)
        raise CommandError(f"{name}: {what}")
    if name == "set_secondary":
        if secondary is None:
            raise CommandError("set_secondary: this scenario has no secondary task (a "
                               "swivel or an elbow task) for the slider to drive")
        lo, hi = SECONDARY_LIMITS[secondary]
        return Command(name, value=_number(msg, lo, hi, "deg" if secondary == "swivel"
                                           else "m"))
    if name == "set_offset":
        axis = msg["axis"]
        if axis not in ("x", "y", "z"):
            raise CommandError(f"set_offset: axis must be 'x', 'y' or 'z', got {axis!r}")
        if axis not in offset_axes:
            raise CommandError(f"set_offset: the hand's task does not control {axis}"
                               if offset_axes else
                               "set_offset: this scenario has no hand task to offset")
        return Command(name, axis=axis, value=_number(msg, -OFFSET_LIMIT_M, OFFSET_LIMIT_M,
                                                      "m"))
    if name == "set_solver":
        if msg["value"] not in solvers:
            raise CommandError(f"set_solver: {msg['value']!r} is not one of {solvers}")
        return Command(name, value=msg["value"])
    if name == "set_method":
        if msg["value"] not in METHOD_NAMES:
            raise CommandError(f"set_method: {msg['value']!r} is not one of "
                               f"{list(METHOD_NAMES)}")
        if inequalities and msg["value"] != "qp":
            raise CommandError("set_method: this scenario avoids collisions, an inequality "
                               "that only the 'qp' method has")
        return Command(name, value=msg["value"])
    if name == "move_obstacle":
        if obstacle is None:
            raise CommandError("move_obstacle: this scenario has no obstacle to move")
        axis = msg["axis"]
        if axis not in ("x", "y", "z"):
            raise CommandError(f"move_obstacle: axis must be 'x', 'y' or 'z', got {axis!r}")
        return Command(name, axis=axis, value=_number(msg, -OBSTACLE_LIMIT_M,
                                                      OBSTACLE_LIMIT_M, "m"))
    return Command(name)


def _depth(text: str) -> int:
    """The deepest nesting of [ and { outside strings (an upper bound is enough)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _finite(x: Any) -> Any:
    """JSON has no NaN/inf: send None instead."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, list):
        return [_finite(v) for v in x]
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    return x


def telemetry(snapshot: dict[str, Any]) -> str:
    """One telemetry message from a snapshot of plain numbers and lists."""
    return json.dumps({"type": "telemetry", **{k: _finite(v) for k, v in snapshot.items()}})
