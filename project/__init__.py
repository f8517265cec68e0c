"""project: assess any tool's point cloud for a task (projection, METHOD.md 8-10).

>>> import project  # doctest: +SKIP
>>> result = project.project("spoon.ply", "scooping_grains", mass=0.05)  # doctest: +SKIP
>>> result.category, result.score  # doctest: +SKIP
"""

from ._candidates import CandidateSet as CandidateSet, build_candidates as build_candidates
from ._gradient import GradientConfig as GradientConfig, RefinedCandidates as RefinedCandidates, refine as refine
from ._gradient import union_fit as union_fit
from ._project import (
    CAVITY_TASKS as CAVITY_TASKS,
    DEFAULT_WEIGHTS as DEFAULT_WEIGHTS,
    MODES as MODES,
    CandidateScores as CandidateScores,
    Alternative as Alternative,
    ProjectionResult as ProjectionResult,
    project as project,
    project_tasks as project_tasks,
    score_candidates as score_candidates,
    vote as vote,
    voted_on as voted_on,
)
from ._evaluate import evaluate as evaluate, find_labelled_tools as find_labelled_tools
from ._dataset import project_dataset as project_dataset, result_to_dict as result_to_dict
from ._metrics import metric1 as metric1, balanced_accuracy as balanced_accuracy
from ._seeding import SeedConfig as SeedConfig, seed_regions as seed_regions
from ._task_functions import TASK_NAMES as TASK_NAMES, TaskFunctionLike as TaskFunctionLike
from ._task_functions import resolve_task_function as resolve_task_function

__all__ = [
    "Alternative", "CandidateScores", "CandidateSet", "DEFAULT_WEIGHTS", "GradientConfig", "MODES",
    "ProjectionResult", "RefinedCandidates", "SeedConfig", "TASK_NAMES", "TaskFunctionLike",
    "balanced_accuracy", "build_candidates", "evaluate", "find_labelled_tools", "metric1", "project",
    "project_dataset", "project_tasks", "refine", "resolve_task_function", "result_to_dict",
    "score_candidates", "seed_regions", "union_fit", "vote",
]
