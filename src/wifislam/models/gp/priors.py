"""Priors on the latent positions X and their terms in the bound.

* :func:`kl_standard_normal`: ``KL(q(X) || N(0, I))`` (DGLVM paper eq. 22).
* Dynamics: a stationary Ornstein-Uhlenbeck (Gauss-Markov) prior along the scan times, one
  independent chain per walk (segment) and per latent dimension. With time scale ``tau_d``,
  ``x_1 ~ N(0, 1)`` and ``x_k | x_{k-1} ~ N(a_k x_{k-1}, 1 - a_k^2)``, ``a_k = exp(-dt_k / tau_d)``:
  the marginal of every scan is N(0, 1), as under DGLVM paper eq. 22, but consecutive scans are close, and
  irregular intervals are respected through ``dt_k``. :func:`kl_dynamics` is its closed-form KL
  against the diagonal q(X) in O(n q); :func:`dynamics_log_density` is ``log p(X)`` at a point
  (for the MAP GPLVM). The OU process is the Markov case of the GP dynamics prior of the
  Bayesian GPLVM literature (exponential covariance ``exp(-|t - t'| / tau)``).
* Motion (not in the paper, off by default): :func:`motion_penalty`, a penalty on the mean walk
  that favours straight runs joined by few sharp turns at a steady pace (what a robot or a person
  in corridors does, and what the Gaussian dynamics priors cannot express: they round corners).
The diversity prior (DGLVM paper eqs. 7-13, ``log det R``) is in :mod:`.diversity`.
"""

from __future__ import annotations

from ..._jax import jnp
from ..constants import LOG2PI

__all__ = ["dynamics_log_density", "kl_dynamics", "kl_standard_normal", "motion_penalty",
           "ou_coefficients"]


def kl_standard_normal(mu, S):
    """KL(q(X) || N(0, I)) for diagonal q: 0.5 sum(mu^2 + S - log S - 1) (DGLVM paper eq. 22)."""
    return 0.5 * jnp.sum(mu**2 + S - jnp.log(S) - 1.0)


def ou_coefficients(times, segment, timescale):
    """Transition coefficients ``a`` (n, q) of the OU chain.

    ``a[k, d] = exp(-(t_k - t_{k-1}) / tau_d)`` when scans k-1 and k belong to the same walk, and 0
    at the first scan of every walk (which then has the N(0, 1) marginal).

    times : (n,) seconds; segment : (n,) int walk ids (scans of a walk contiguous, in time order);
    timescale : (q,) tau in seconds.
    """
    dt = jnp.diff(times, prepend=times[:1])
    same = jnp.concatenate([jnp.zeros(1, bool), segment[1:] == segment[:-1]])
    a = jnp.exp(-dt[:, None] / timescale[None, :])
    return jnp.where(same[:, None], a, 0.0)


def _ou_expected_log_density(mu, S, a):
    """E_q[log p(X)] under the OU chain with coefficients a (n, q)."""
    v = 1.0 - a**2  # conditional variances (1 at chain starts)
    mu_prev = jnp.concatenate([jnp.zeros_like(mu[:1]), mu[:-1]], axis=0)
    S_prev = jnp.concatenate([jnp.zeros_like(S[:1]), S[:-1]], axis=0)
    sq = (mu - a * mu_prev) ** 2 + S + a**2 * S_prev
    return jnp.sum(-0.5 * (LOG2PI + jnp.log(v)) - 0.5 * sq / v)


def kl_dynamics(mu, S, times, segment, timescale):
    """KL(q(X) || p_OU(X)) in closed form, O(n q).

    KL = E_q[log q] - E_q[log p] with E_q[log q] = -0.5 sum log(2 pi e S) and, per step,
    E_q[(x_k - a x_{k-1})^2] = (mu_k - a mu_{k-1})^2 + S_k + a^2 S_{k-1}.
    """
    a = ou_coefficients(times, segment, timescale)
    neg_entropy = -0.5 * jnp.sum(LOG2PI + 1.0 + jnp.log(S))
    return neg_entropy - _ou_expected_log_density(mu, S, a)


def dynamics_log_density(X, times, segment, timescale):
    """log p_OU(X) at a point X (n, q) (the MAP GPLVM's dynamics prior)."""
    a = ou_coefficients(times, segment, timescale)
    return _ou_expected_log_density(X, jnp.zeros_like(X), a)


def _steps(mu, times, segment):
    """Steps of the latent walk per typical scan interval: ``(v (n, q), valid (n,))``.

    ``v_k = (x_k - x_{k-1}) tau / dt_k`` with ``tau`` the median interval between consecutive scans
    of one walk; ``valid[k]`` when scans k-1 and k belong to one walk (and ``v_k`` is 0 otherwise).
    """
    dt = jnp.diff(times, prepend=times[:1])
    same = jnp.concatenate([jnp.zeros(1, bool), segment[1:] == segment[:-1]])
    tau = jnp.nanmedian(jnp.where(same, dt, jnp.nan))
    tau = jnp.where(jnp.isfinite(tau) & (tau > 0), tau, 1.0)
    valid = same & (dt > 0)
    c = jnp.where(valid, tau / jnp.where(valid, dt, 1.0), 0.0)
    mu_prev = jnp.concatenate([mu[:1], mu[:-1]])
    return c[:, None] * (mu - mu_prev), valid


def motion_penalty(mu, times, segment, speed_weight=1.0):
    """The motion prior's penalty on the latent walk (negative log of an unnormalised prior factor).

    ``sum_k ||v_{k+1} - v_k|| / vbar  +  speed_weight * sum_k (||v_k|| / vbar - 1)^2``

    with ``v_k`` the steps (:func:`_steps`) and ``vbar`` their mean length. The first term is the
    total turning of the walk, an L1 (trend-filtering) penalty on the change of step: it favours
    straight runs joined by few, sharp turns, where a Gaussian on the change (a second-order GP
    prior) would round every corner. The second favours a steady pace. Both are invariant to the
    scale of the latent space, so they do not compete with the scale set by the dynamics prior.
    A turn or pace change across two walks is not counted. Applied to the variational means (the
    mean walk), with its normaliser held constant: a penalty, not part of the KL.

    Measured (simulated floors and UW, see the README): the runs come out straighter and the map
    ATE lower, but a right-angled corner is often cut into two half turns (under L1 those cost
    only ~8 % more than one sharp turn), so the corner angles do not improve.
    """
    v, valid = _steps(mu, times, segment)
    speed = jnp.sqrt(jnp.sum(v**2, axis=1) + 1e-24)
    n_steps = jnp.maximum(jnp.sum(valid), 1)
    vbar = jnp.sum(jnp.where(valid, speed, 0.0)) / n_steps + 1e-12
    turn_ok = valid & jnp.concatenate([valid[1:], jnp.zeros(1, bool)])  # v_k and v_{k+1} exist
    v_next = jnp.concatenate([v[1:], v[-1:]])
    turns = jnp.sqrt(jnp.sum((v_next - v) ** 2, axis=1) + 1e-24 * vbar**2)
    turning = jnp.sum(jnp.where(turn_ok, turns, 0.0)) / vbar
    pace = jnp.sum(jnp.where(valid, (speed / vbar - 1.0) ** 2, 0.0))
    return turning + speed_weight * pace
