"""sims_mjx: the five task simulations (MuJoCo scenes, MJX and MuJoCo C engines), issue 3.

A p-tool becomes a fixed number of primitives in a task's frame (:func:`tool_geometry`),
each task module (``sims_mjx.tasks.<name>``) builds the scene, the fixed control schedule
and the measurement, and :func:`simulate` runs a batch on either engine, three jittered
runs per p-tool, failures flagged. :func:`label_ptools` labels long lists in resumable
chunks.
"""

import ptool_jax as _pt  # noqa: F401  (enables float64 in JAX)

from ._engines import ENGINES as ENGINES, Trajectory as Trajectory, run_models as run_models
from ._geometry import TASK_DIRECTIONS as TASK_DIRECTIONS, attach_tool as attach_tool
from ._geometry import task_rotation as task_rotation, tool_geometries as tool_geometries
from ._geometry import tool_geometry as tool_geometry
from ._label import label_ptools as label_ptools
from ._simulate import DEFAULT_ENGINE as DEFAULT_ENGINE, SimResult as SimResult, simulate as simulate
from ._types import Measurement as Measurement, TaskModule as TaskModule, ToolGeometry as ToolGeometry
from .examples import EXAMPLE_TOOLS as EXAMPLE_TOOLS
from .tasks import TASK_NAMES as TASK_NAMES, get_task as get_task

__all__ = [
    "DEFAULT_ENGINE",
    "ENGINES",
    "EXAMPLE_TOOLS",
    "Measurement",
    "SimResult",
    "TASK_DIRECTIONS",
    "TASK_NAMES",
    "TaskModule",
    "ToolGeometry",
    "Trajectory",
    "attach_tool",
    "get_task",
    "label_ptools",
    "run_models",
    "simulate",
    "task_rotation",
    "tool_geometries",
    "tool_geometry",
]
