"""Defaults shared by the API and the CLI (no heavy imports, so ``ptool --help`` stays fast)."""

__all__ = ["DEFAULT_WEIGHTS"]

#: ``(w_fit, w_task)`` of the vote. The paper used (1, 1). Chosen on ToolWeb only
#: (``benchmarks/vote_weights.py``: the 113 ToolWeb meshes projected, every candidate
#: kept): with the task weight halved, accuracy with the shipped thresholds rose on
#: every task (mean over the five 0.46 -> 0.53) and the mean Spearman correlation with
#: the targets from 0.28 to 0.32, the highest of the weights tried (0 to 2).
#: An argmax over thousands of candidates favours the few whose task output is
#: extrapolated upwards; a lower task weight asks more of the fit.
DEFAULT_WEIGHTS = (1.0, 0.5)
