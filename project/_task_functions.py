"""How projection reaches a task function: by task name (the shipped model) or any object
with ``predict(features (..., 31)) -> (...,)``, ``category(raw) -> 1..4`` and ``name``."""

from __future__ import annotations

from typing import Any, Protocol

__all__ = ["TaskFunctionLike", "resolve_task_function", "TASK_NAMES"]

from sims_mjx.tasks import TASK_NAMES


class TaskFunctionLike(Protocol):
    """What projection needs from a task function (``train.TaskFunction`` is one)."""

    task: str

    def predict(self, features: Any) -> Any: ...

    def category(self, raw: Any) -> Any: ...


_CACHE: dict[str, Any] = {}


def resolve_task_function(task: str | TaskFunctionLike) -> tuple[str, TaskFunctionLike]:
    """``(task name, task function)`` for a task name or a task-function object.

    Raises:
      ValueError: an unknown task name (the message lists the valid ones).
    """
    if isinstance(task, str):
        if task not in TASK_NAMES:
            raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASK_NAMES)}")
        if task not in _CACHE:
            from train import TaskFunction

            _CACHE[task] = TaskFunction.load(task)
        return task, _CACHE[task]
    for attr in ("predict", "category"):
        if not callable(getattr(task, attr, None)):
            raise TypeError(f"a task function needs a callable .{attr}(); got {type(task).__name__}")
    name = getattr(task, "task", None) or getattr(task, "name", None) or "custom"
    return str(name), task
