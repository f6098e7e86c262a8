"""The package's defaults that more than one layer reads (the CLI, the pipeline, ``reproduce``).

Kept in a module of its own with no imports, so that ``wifislam --help`` can show them without
loading the models.
"""

__all__ = ["DEFAULT_MAX_ITER", "DEFAULT_PRESET", "PRESETS"]

#: L-BFGS iterations of a fit, the same for ``wifislam fit`` and ``wifislam reproduce`` (so the
#: tutorial's numbers are the table's). Between 400 and 1000 iterations the maps move by less
#: than their spread over seeds (``benchmarks/choose_defaults.py``); a fit that stops here
#: reports how much its objective still moved over its last 50 iterations.
DEFAULT_MAX_ITER = 400

#: Named settings on top of each method's paper settings (``wifislam.slam.pipeline.METHODS``):
#: ``paper`` is the paper's model as published (what ``reproduce`` runs); ``recommended`` (the
#: CLI default) is what gave the best maps, measured on simulated floors and on training laps by
#: ``benchmarks/choose_defaults.py`` (README, "Defaults"): a 2-D latent space, so that the latent
#: space is the map, with the motion prior.
PRESETS = {
    "paper": {},
    "recommended": {
        "bgplvm": {"latent_dim": 2, "dynamics": True, "motion_prior": 1.0},
        "dglvm": {"latent_dim": 2, "motion_prior": 1.0},
    },
}

#: The preset ``wifislam fit`` uses when ``--preset`` is not given.
DEFAULT_PRESET = "recommended"
