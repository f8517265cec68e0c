"""train: task functions — GP regression from labelled p-tools to a task's real-valued output.

Pipeline (METHOD.md 7): labelled p-tools (Gazebo outputs or ptool's simulations) ->
exact ARD squared-exponential GP (tinygp, float64, optax) -> dimension elimination
(range / lengthscale < 1 dropped) -> optional balancing (interpolated p-tools, uniform
predicted categories, relabelled) -> final GP -> :class:`TaskFunction` (``.npz``).

>>> import train
>>> tf = train.TaskFunction.load("cutting_lasagna")  # doctest: +SKIP
>>> tf.category(tf.predict_ptools(vectors))  # doctest: +SKIP
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._balance import (  # noqa: E402
    VALID_RANGES as VALID_RANGES,
    BalanceResult as BalanceResult,
    balanced_candidates as balanced_candidates,
    close_pairs as close_pairs,
    draw_balanced as draw_balanced,
    interpolate_pairs as interpolate_pairs,
    valid_ptools as valid_ptools,
)
from ._dataset import (  # noqa: E402
    GAZEBO_TASKS as GAZEBO_TASKS,
    GAZEBO_THRESHOLDS as GAZEBO_THRESHOLDS,
    Labeller as Labeller,
    TrainingSet as TrainingSet,
    gazebo_set as gazebo_set,
    label_resumable as label_resumable,
    labelled_set as labelled_set,
    simulation_labeller as simulation_labeller,
    split_holdout as split_holdout,
    thresholds_for as thresholds_for,
)
from ._elimination import (  # noqa: E402
    EliminationResult as EliminationResult,
    EliminationRound as EliminationRound,
    eliminate_dimensions as eliminate_dimensions,
    importances as importances,
)
from ._gp import (  # noqa: E402
    FitConfig as FitConfig,
    HyperFit as HyperFit,
    Standardisation as Standardisation,
    build_gp as build_gp,
    condition as condition,
    fit_hyperparameters as fit_hyperparameters,
    init_params as init_params,
    neg_log_likelihood as neg_log_likelihood,
    standardise as standardise,
)
from ._calibrate import calibrate_thresholds as calibrate_thresholds  # noqa: E402
from ._task_function import (  # noqa: E402
    FEATURE_NAMES as FEATURE_NAMES,
    TASK_NAMES as TASK_NAMES,
    TaskFunction as TaskFunction,
    TaskFunctionArrays as TaskFunctionArrays,
    categorise as categorise,
    data_sha256 as data_sha256,
    predict_features as predict_features,
    ptool_features as ptool_features,
)
from ._train import (  # noqa: E402
    OUTPUTS as OUTPUTS,
    TrainResult as TrainResult,
    build_task_function as build_task_function,
    holdout_metrics as holdout_metrics,
    train_task as train_task,
    transform_output as transform_output,
)

__all__ = [
    "VALID_RANGES", "BalanceResult", "balanced_candidates", "close_pairs", "draw_balanced", "interpolate_pairs",
    "valid_ptools", "GAZEBO_TASKS", "GAZEBO_THRESHOLDS", "Labeller", "TrainingSet", "gazebo_set", "label_resumable",
    "labelled_set", "simulation_labeller", "split_holdout", "thresholds_for", "EliminationResult",
    "EliminationRound", "eliminate_dimensions", "importances", "FitConfig", "HyperFit", "Standardisation",
    "build_gp", "condition", "fit_hyperparameters", "init_params", "neg_log_likelihood", "standardise",
    "calibrate_thresholds", "FEATURE_NAMES", "TASK_NAMES", "TaskFunction", "TaskFunctionArrays", "categorise",
    "data_sha256", "predict_features", "ptool_features", "OUTPUTS", "TrainResult", "build_task_function",
    "holdout_metrics", "train_task", "transform_output",
]
