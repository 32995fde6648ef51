"""The registry of built-in task types: each class declares itself once (its task-file
``type``, keys and size, its compiled kind and the arguments of its twin: see
:class:`qpik.tasks.Task`), and :mod:`qpik.engine` and :mod:`qpik.taskfile` look it up
here. A type is registered by decorating its class with :func:`register`.
"""

from __future__ import annotations

from typing import Any

from ..errors import QpikError
from .base import Task

#: name (the class's ``name``, a task file's ``type``) -> class
TASK_TYPES: dict[str, type[Task]] = {}


class UnknownTaskTypeError(QpikError, KeyError):
    """A task type that no built-in class declares."""

    def __str__(self) -> str:  # (KeyError's str would quote the message)
        return str(self.args[0])


class Choice(tuple):
    """A task-file key whose value is one of these strings."""

    def __new__(cls, *values: str) -> Choice:
        return super().__new__(cls, values)


def register(cls: type[Task]) -> type[Task]:
    """Register a built-in task type (a class decorator); checks its declaration."""
    name = cls.__dict__.get("name")
    if not isinstance(name, str) or name in TASK_TYPES:
        raise TypeError(f"{cls.__name__}: a registered task type needs a name of its own "
                        f"(got {name!r}; taken: {sorted(TASK_TYPES)})")
    if cls.compiled_kind is None:
        raise TypeError(f"{cls.__name__}: a built-in task type declares its compiled_kind")
    if cls.file_keys is not None and cls.from_file.__func__ is Task.from_file.__func__:
        raise TypeError(f"{cls.__name__}: file_keys without from_file")
    if not set(cls.file_required) <= set(cls.file_keys or ()):
        raise TypeError(f"{cls.__name__}: file_required {cls.file_required} names keys that "
                        "file_keys does not declare")
    TASK_TYPES[name] = cls
    return cls


def task_type(name: str) -> type[Task]:
    """The registered class of ``name``; UnknownTaskTypeError naming the known ones."""
    try:
        return TASK_TYPES[name]
    except KeyError:
        raise UnknownTaskTypeError(f"unknown task type {name!r}; the built-in types are "
                                   f"{sorted(TASK_TYPES)}") from None


def file_types() -> dict[str, type[Task]]:
    """The types that task files take: ``type`` -> class."""
    return {k: c for k, c in TASK_TYPES.items() if c.file_keys is not None}


def is_builtin(task: Any) -> bool:
    """Whether ``task`` is exactly a registered type (a user's subclass is not: its own
    _evaluate is called back by the compiled step)."""
    cls = type(task)
    return TASK_TYPES.get(getattr(cls, "name", None)) is cls


#: A task file's target sub-table of a pose ("position" in m, "rpy_deg" in degrees) and
#: of a point (position only).
POSE_TARGET: dict[str, Any] = {"position": list, "rpy_deg": list}
POSITION_TARGET: dict[str, Any] = {"position": list}
