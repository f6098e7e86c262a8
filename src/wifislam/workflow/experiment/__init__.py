"""The paper's experiment (section 5), rerunnable on any trace with ground truth:
``wifislam reproduce``.

==============  ================================================================
:mod:`.specs`    the rows of the comparison (methods and their settings)
:mod:`.runs`     one run: fit on one lap, localize the other, score both
:mod:`.summary`  means over seeds, the markdown table
:mod:`.figures`  the paper's figures from the runs' data
:mod:`.protocol` :func:`run_experiment`: all runs, then results.json/.md and figures
:mod:`.phones`   :func:`run_phone_experiment`: joint maps of phone walks (PDR + WiFi)
==============  ================================================================
"""

from .phones import PHONE_METHODS, is_phone_data, run_phone_experiment, run_phone_groups
from .protocol import run_experiment
from .runs import run_one
from .specs import METHODS, REPRODUCE_MAX_ITER, MethodSpec

__all__ = ["METHODS", "MethodSpec", "PHONE_METHODS", "REPRODUCE_MAX_ITER", "is_phone_data",
           "run_experiment", "run_one", "run_phone_experiment", "run_phone_groups"]
