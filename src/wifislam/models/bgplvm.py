"""The Bayesian GPLVM (Titsias & Lawrence 2010): the DGLVM without its diversity prior.

The secondary model of the DGLVM paper (its baseline): the same estimator as
:class:`.dglvm.DGLVM` with ``diversity = 0`` and, by default, the N(0, I) prior in place of the
dynamics prior.
"""

from __future__ import annotations

from .dglvm import DGLVM

__all__ = ["BayesianGPLVM"]


class BayesianGPLVM(DGLVM):
    """The Bayesian GPLVM: :class:`.dglvm.DGLVM` with ``diversity = 0``.

    Same parameters as :class:`.dglvm.DGLVM`; by default without the dynamics prior
    (``dynamics=True`` gives the dynamical variant). The signature is written out because
    scikit-learn reads an estimator's settings from its constructor's.
    """

    method = "bgplvm"

    def __init__(
        self,
        latent_dim: int = 10,
        num_inducing: int = 50,
        dynamics: bool = False,
        diversity: float = 0.0,
        dynamics_timescale: float | None = None,
        back_constraints: bool = False,
        init: str = "pca",
        init_noise_iters: int = 100,
        preprocessing="auto",
        jitter: float = 1e-6,
        diversity_block_size: int | None = None,
        max_iter: int = 1000,
        time_budget: float | None = None,
        tol: float = 1e-9,
        n_restarts: int = 1,
        seed: int = 0,
        min_ap_scans: int = 1,
        motion_prior: float = 0.0,
        odometry: bool = False,
        odometry_noise: float = 0.1,
        odometry_placement: str = "pose_graph",
        closure_weight: float = 1.0,
        solver: str = "auto",
        batch_size: int | None = None,
        floor_plan=None,
    ):
        settings = dict(locals())
        settings.pop("self")
        settings.pop("__class__", None)  # the cell of super()
        super().__init__(**settings)
