"""The package's defaults that more than one layer reads (the CLI, the pipeline, ``reproduce``).

Kept in a module of its own with no imports, so that ``wifislam --help`` can show them without
loading the models.
"""

__all__ = ["DEFAULT_MAX_ITER", "DEFAULT_PRESET", "WEINBERG_K"]

#: L-BFGS iterations of a fit, the same for ``wifislam fit`` and ``wifislam reproduce`` (so the
#: tutorial's numbers are the table's). Between 400 and 1000 iterations the maps move by less
#: than their spread over seeds (``benchmarks/choose_defaults.py``); a fit that stops here
#: reports how much its objective still moved over its last 50 iterations.
DEFAULT_MAX_ITER = 400

#: The preset ``wifislam fit`` uses when ``--preset`` is not given: ``recommended``, the settings
#: that gave the best maps (``wifislam.models.registry`` holds the presets of each method;
#: ``benchmarks/choose_defaults.py`` measured them, README "Defaults"). ``paper`` is the paper's.
DEFAULT_PRESET = "recommended"

#: Weinberg's step-length constant K of pedestrian dead reckoning (metres per (m/s^2)^(1/4)),
#: fitted on the ILC F4 training walks (:mod:`wifislam.walks.pdr`, which uses it; ``wifislam pdr
#: --help`` shows it)
WEINBERG_K = 0.385
#: Exponent b of the step length's cadence term ``(d / REFERENCE_INTERVAL_S)^b`` (fitted on the
#: ILC F4 training walks with ``WEINBERG_K``; :mod:`wifislam.walks.pdr`, and the inertial
#: simulator, which runs the model backwards)
CADENCE_EXPONENT = 0.9
#: The step interval at which the cadence term is 1, seconds
REFERENCE_INTERVAL_S = 0.5
