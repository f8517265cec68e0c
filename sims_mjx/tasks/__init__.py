"""Registry of the five task simulations: one module per task (see ``sims_mjx._types.TaskModule``)."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["TASK_NAMES", "get_task"]

TASK_NAMES: tuple[str, ...] = (
    "hammering_nail",
    "lifting_pancake",
    "rolling_dough",
    "cutting_lasagna",
    "scooping_grains",
)


def get_task(name: str) -> ModuleType:
    """The task module for ``name``; ``ValueError`` listing the valid names otherwise."""
    if name not in TASK_NAMES:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(TASK_NAMES)}")
    return importlib.import_module(f"{__name__}.{name}")
