"""The expected log-likelihood of new scans under a fitted model's q(U) (test-time inference).

For a new scan ``y*`` (observed APs ``O``) and ``q(x*) = N(m*, diag(s*))``, with q(U) fixed at the
training optimum (``beta``, ``Kuu_inv``, ``Sigma_inv`` of :class:`.bound.SparsePosterior`), the
expected log-likelihood is

    sum_{j in O} E_{q(x*)} E_{q(u_j)} E_{p(f|u_j)} log N(y*_j | f, sigma2)

where, with the single-scan psi statistics (psi0*, psi1*, psi2*),

    E[(y_j - f)^2] = y_j^2 - 2 y_j psi1* beta_j + beta_j^T psi2* beta_j
                     + psi0* - tr(Kuu_inv psi2*) + tr(Sigma_inv_j psi2*).

It is the data term of :class:`.likelihoods.Predictive`; the inference that maximises it is
:mod:`..inference`.
"""

from __future__ import annotations

from ..._jax import jax, jnp
from ..constants import LOG2PI
from . import not_heard
from .bound import SparsePosterior
from .kernels import _psi2_rows, psi1

__all__ = ["scan_expected_loglik", "expected_loglik"]


def scan_expected_loglik(post: SparsePosterior, y, obs, m, s, threshold=None, eps=None):
    """Expected log-likelihood of one scan y (p,) with observed mask obs (p,) at q(x) = N(m, s);
    with ``threshold`` (p,) and ``eps`` (preprocessing "censored"), the APs not heard count too,
    as readings below ``threshold`` or missed (:func:`.not_heard.censored_loglik`)."""
    p1 = psi1(m[None], s[None], post.Z, post.variance, post.lengthscales)[0]  # (k,)
    k = post.Z.shape[0]
    p2 = _psi2_rows(m[None], s[None], post.Z, post.variance, post.lengthscales)[0].reshape(k, k)
    B = post.beta  # (k, p)
    quad = jnp.sum((p2 @ B) * B, axis=0)  # beta_j^T psi2 beta_j, (p,)
    tr_kuu = jnp.sum(post.Kuu_inv * p2)
    if post.Sigma_inv.ndim == 2:
        tr_sig = jnp.sum(post.Sigma_inv * p2)
    else:
        tr_sig = jnp.einsum("pab,ab->p", post.Sigma_inv, p2)
    mean = p1 @ B
    ef2 = quad + post.variance - tr_kuu + tr_sig  # E f^2
    sq = y**2 - 2.0 * y * mean + ef2
    ll = -0.5 * (LOG2PI + jnp.log(post.noise)) - 0.5 * sq / post.noise
    out = jnp.sum(jnp.where(obs, ll, 0.0))
    if threshold is None:
        return out
    var = jnp.maximum(ef2 - mean**2, 0.0)
    return out + not_heard.censored_loglik(mean, var, threshold, obs.astype(mean.dtype),
                                           post.noise, eps)


def expected_loglik(post: SparsePosterior, Y, obs, m, s, censor=None):
    """:func:`scan_expected_loglik` summed over the scans (k, p) of ``Y``; ``censor``: None or
    ``{"threshold": (k, p), "eps": ()}`` (:func:`.not_heard.new_scan_censoring`)."""
    if censor is None:
        per_scan = jax.vmap(scan_expected_loglik, in_axes=(None, 0, 0, 0, 0))
        return jnp.sum(per_scan(post, Y, obs, m, s))
    per_scan = jax.vmap(scan_expected_loglik, in_axes=(None, 0, 0, 0, 0, 0, None))
    return jnp.sum(per_scan(post, Y, obs, m, s, censor["threshold"], censor["eps"]))
