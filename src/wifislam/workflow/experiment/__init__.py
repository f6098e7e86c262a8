"""The paper's experiment (section 5), rerunnable on any trace with ground truth: ``wifislam
reproduce``. See :mod:`.protocol`."""

from .protocol import METHODS, MethodSpec, REPRODUCE_MAX_ITER, paired_verdict, run_experiment, run_one

__all__ = ["METHODS", "MethodSpec", "REPRODUCE_MAX_ITER", "paired_verdict", "run_experiment",
           "run_one"]
