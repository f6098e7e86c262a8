"""Numerical constants shared by the GP models (one definition each)."""

from __future__ import annotations

__all__ = ["LOG2PI", "NOISE_FLOOR", "VAR_FLOOR", "PREDICTIVE_VAR_FLOOR"]

#: log(2 pi)
LOG2PI = 1.8378770664093453
#: smallest noise variance (in squared signal units); keeps the bounds away from the degenerate
#: zero-noise solution
NOISE_FLOOR = 1e-6
#: smallest variational variance of q(X) (training and test-time inference)
VAR_FLOOR = 1e-8
#: smallest predictive variance of the latent signal f
PREDICTIVE_VAR_FLOOR = 1e-12
