"""The LOOCV evaluation of DESIGN.md 6: runner, figures and the ``hdb_evaluate`` command line."""

from hdb_collab.evaluation.runner import EvaluationConfig, Results, evaluate

__all__ = ["EvaluationConfig", "Results", "evaluate"]
