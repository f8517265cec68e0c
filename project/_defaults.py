"""Defaults shared by the API and the CLI (no heavy imports, so ``ptool --help`` stays fast)."""

__all__ = ["CAVITY_TASKS", "DEFAULT_WEIGHTS", "GRADIENT_STEPS"]

#: ``(w_fit, w_task)`` of the vote. The paper used (1, 1). Chosen on ToolWeb only
#: (``benchmarks/vote_weights.py``: the 113 ToolWeb meshes projected, every candidate
#: kept, the vote replayed per task weight). An argmax over thousands of candidates
#: favours the few whose task output is extrapolated upwards, so the higher the task
#: weight, the more the winners' categories are inflated above the thresholds (which are
#: calibrated on each tool's best reference p-tool). Measured 2026-12-16, mean over the
#: five tasks, paired bootstrap over the tools: task weight 0.25 against 0.5 (the default
#: until then), accuracy +0.032 (95% interval 0.011 to 0.054), higher or equal on every
#: task, Spearman with the targets +0.006 (-0.034 to 0.044); against 1, accuracy +0.087.
#: Weight 0.1 scored a little higher still on accuracy but lowered the rolling and
#: cutting Spearman correlations by 0.08 and 0.06; weight 0 (fit only) ranks worse.
DEFAULT_WEIGHTS = (1.0, 0.25)

#: Adam steps of the gradient-guided refinement (``GradientConfig.steps``).
GRADIENT_STEPS = 40

#: Tasks whose action part must hold the material in a cavity. For these, projection does
#: not vote for a candidate whose action part is a superparaboloid fitted to the convex cap
#: of a solid (``ptool_jax.is_cap``, from the cloud's normals; a cloud without normals has
#: no caps): a bottle's shoulder fits a superparaboloid as well as a bowl does.
CAVITY_TASKS = ("scooping_grains",)
