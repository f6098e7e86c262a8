"""The likelihoods of the DGLVM objective: the data term ``sum_j F_j`` of DGLVM paper eq. 6.

* :class:`Gaussian`: every heard reading ``y_ij = f_j(x_i) + e``, ``e ~ N(0, sigma2)``; the
  term is the collapsed sparse-GP bound (Titsias & Lawrence 2010 eq. 14; DGLVM paper eqs. 18-26)
  from the statistics of :func:`.bound.bound_stats`, per AP where readings are missing.
* :class:`Censored`: :class:`Gaussian` plus the APs a scan did not hear, each a reading below
  its walk's sensitivity or a miss (:func:`.not_heard.censored_loglik`, :mod:`.not_heard`).
* :class:`CensoredAugmented`: the same model as :class:`Censored`, its not-heard readings as
  latent ones with a variational q (:func:`.not_heard.augmented_bound`, and with
  ``local_depth`` :func:`.not_heard.local_bound`): one shared q(U) covariance, about the dense
  bound's cost, for floors with thousands of APs.
* :class:`Predictive`: new scans' expected log-likelihood under the fitted q(U) held fixed
  (:func:`.predictive.expected_loglik`), with the censored not-heard term when the model has it:
  the data term of new-scan inference.

With ``walk_offsets`` (the odometry model), each walk's signal offsets (``b_w + c_wj``,
:func:`..odometry.signal_offsets`) are taken out of its heard readings first, and they move its
censoring threshold too.
"""

from __future__ import annotations

from ..._jax import jnp
from .. import odometry
from . import not_heard
from .bound import MaskBlocks, SparsePosterior, bound_from_stats, bound_stats
from .predictive import expected_loglik
from .terms import Term, static, term

__all__ = ["Gaussian", "Censored", "CensoredAugmented", "Predictive"]


def _signals(Y, P, data, walk_offsets):
    """``Y`` less each walk's signal offsets on its heard readings (``data["odometry"]``:
    ``walk`` (n,), ``heard`` (n, p)) where ``walk_offsets``; else ``Y``."""
    return odometry.offset_signals(Y, data["odometry"], P) if walk_offsets else Y


class _Collapsed(Term):
    """What :class:`Gaussian` and :class:`Censored` share: the collapsed bound."""

    def _bound(self, P, data):
        """(statistics, bound) of the heard readings (:func:`.bound.bound_stats`)."""
        Y = _signals(data["Y"], P, data, self.walk_offsets)
        kern = (P["Z"], P["variance"], P["lengthscales"])
        st = bound_stats(Y, P["mu"], P["S"], *kern, data.get("mask"))
        return st, bound_from_stats(st, *kern, P["noise"], self.jitter * P["variance"])

    def add_to(self, F, t):
        return F + t["data"]


@term
class Gaussian(_Collapsed):
    """The collapsed bound ``sum_j F_j`` of the heard readings.

    jitter : Kuu jitter relative to the kernel variance (``Kuu + jitter * variance * I``)
    walk_offsets : take each walk's signal offsets out of its readings (odometry models)

    Reads ``data``: ``Y`` (n, p) (0 where not heard), optional ``mask`` (n, p) 0/1 or a
    :class:`.bound.MaskBlocks`, and with ``walk_offsets`` ``odometry`` (``walk``, ``heard``).
    ``terms`` -> ``{"data": F}`` (nats), added to the objective.
    """

    jitter: object = 1e-6
    walk_offsets: bool = static(False)

    def terms(self, P, data):
        return {"data": self._bound(P, data)[1]}


@term
class Censored(_Collapsed):
    """:class:`Gaussian` plus the not-heard readings as censored ones: their expected
    log-likelihood ``E log(eps + (1 - eps) Phi((s_i - f_ij) / sigma))`` and ``log(1 - eps)`` for
    each heard one (:func:`.not_heard.censored_loglik`), ``s_i`` the walk's sensitivity (less its
    signal offsets), ``eps`` the learned miss rate (``P[not_heard.PARAM]``).

    Reads ``data`` as :class:`Gaussian` plus ``mask`` (required) and ``censor_s`` (n,) each scan's
    walk sensitivity (:func:`.not_heard.sensitivities`). ``terms`` -> ``{"data": F + censored}``.
    """

    jitter: object = 1e-6
    walk_offsets: bool = static(False)

    minibatch_unsupported = (
        "preprocessing 'censored' is fitted by the full-batch solver only: its not-heard term "
        "is written with the moments of f under the collapsed optimal q(U) of all the scans "
        "(not_heard.f_moments), which the stochastic solver's explicit q(U) has no form of "
        "yet; pass solver='lbfgs', or preprocessing='missing' for the stochastic solver")

    def terms(self, P, data):
        st, F = self._bound(P, data)
        mask = data["mask"]
        heard = mask.mask if isinstance(mask, MaskBlocks) else mask
        threshold = _censor_threshold(P, data, heard, self.walk_offsets)
        mean, var = not_heard.f_moments(st, P["mu"], P["S"], P["Z"], P["variance"],
                                        P["lengthscales"], P["noise"],
                                        self.jitter * P["variance"])
        return {"data": F + not_heard.censored_loglik(
            mean, var, threshold, heard, P["noise"], not_heard.miss_rate(P[not_heard.PARAM]))}


def _censor_threshold(P, data, heard, walk_offsets):
    """(n, p) each not-heard reading's threshold: the walk's sensitivity ``data["censor_s"]``
    less its signal offsets (odometry models)."""
    threshold = jnp.broadcast_to(data["censor_s"][:, None], heard.shape)
    if walk_offsets and "odo_offset" in P:
        threshold = threshold - odometry.signal_offsets(P)[data["odometry"]["walk"]]
    return threshold


@term
class CensoredAugmented(Term):
    """The model of :class:`Censored` by data augmentation (:func:`.not_heard.augmented_bound`):
    each not-heard reading a latent one below the walk's sensitivity (or missed), with a
    variational q; the collapsed bound of the completed matrix (one psi2 shared by every AP, as
    the -92 dBm fill's) in place of the per-AP bound and the Gauss-Hermite sums. A lower bound on
    the same marginal likelihood, looser than :class:`Censored`'s, at a fraction of its cost when
    there are thousands of APs (``benchmarks/censored_many_aps.py``).

    jitter : Kuu jitter relative to the kernel variance
    walk_offsets : take each walk's signal offsets out of its readings and thresholds
    sweeps : fixed-point sweeps of the not-heard readings' q (:data:`.not_heard.AUGMENTED_SWEEPS`)
    refit : re-optimise q(U) after the last sweep (the default); False keeps the q(U) of the
        previous readings (the threshold fill at one sweep): a looser bound, one (m, n) by
        (n, p) product and the moments of q(y*) cheaper (:func:`.not_heard.augmented_bound`)
    local_depth : None, or the depth (noise standard deviations below the threshold) of the
        fixed q(y*) of the not-heard readings far from where their AP was heard, the others'
        q adapted as with ``sweeps=1, refit=False`` (:func:`.not_heard.local_bound`; reads
        ``data["censor_cells"]``, :func:`.not_heard.local_cells`; ``sweeps`` and ``refit``
        are not read)

    Reads ``data`` as :class:`Censored` (any ``mask``: only its 0/1 array is read), and
    ``censor_cells`` with ``local_depth``. ``terms`` -> ``{"data": bound}``.
    """

    jitter: object = 1e-6
    walk_offsets: bool = static(False)
    sweeps: int = static(not_heard.AUGMENTED_SWEEPS)
    refit: bool = static(True)
    local_depth: object = static(None)

    minibatch_unsupported = (
        "the augmented censored term is fitted by the full-batch solver only (its q(U) is the "
        "collapsed optimum of all the scans); pass solver='lbfgs'")

    def terms(self, P, data):
        Y = _signals(data["Y"], P, data, self.walk_offsets)
        mask = data["mask"]
        heard = mask.mask if isinstance(mask, MaskBlocks) else mask
        if self.local_depth is not None:
            threshold = data["censor_s"]  # (n,): per scan, unless the offsets move it per AP
            if self.walk_offsets and "odo_offset" in P:
                threshold = _censor_threshold(P, data, heard, self.walk_offsets)
            return {"data": not_heard.local_bound(
                Y, threshold, P["mu"], P["S"], P["Z"], P["variance"], P["lengthscales"],
                P["noise"], self.jitter * P["variance"],
                not_heard.miss_rate(P[not_heard.PARAM]), data["censor_cells"], self.local_depth)}
        threshold = _censor_threshold(P, data, heard, self.walk_offsets)
        return {"data": not_heard.augmented_bound(
            Y, heard, threshold, P["mu"], P["S"], P["Z"], P["variance"], P["lengthscales"],
            P["noise"], self.jitter * P["variance"], not_heard.miss_rate(P[not_heard.PARAM]),
            self.sweeps, self.refit)}

    def add_to(self, F, t):
        return F + t["data"]


@term
class Predictive(Term):
    """New scans' expected log-likelihood with the fitted q(U) (``posterior``) held fixed.

    posterior : the fitted model's :class:`.bound.SparsePosterior`
    censor : None, or ``{"threshold": (k, p), "eps": ()}`` (:func:`.not_heard.new_scan_censoring`)
    walk_offsets : the new walks' own signal offsets (``P["odo_offset"]``, ...) are taken out of
        their readings and thresholds

    Reads ``data``: ``Y`` (k, p) (0 where not heard), ``obs`` (k, p) bool, and with
    ``walk_offsets`` ``odometry`` (``walk``, ``heard``). ``terms`` -> ``{"data": ell}``.
    """

    posterior: SparsePosterior
    censor: object = None
    walk_offsets: bool = static(False)

    def terms(self, P, data):
        Y = _signals(data["Y"], P, data, self.walk_offsets)
        censor = self.censor
        if self.walk_offsets and censor is not None:  # the new walks' offsets move it too
            censor = dict(censor, threshold=censor["threshold"]
                          - odometry.signal_offsets(P)[data["odometry"]["walk"]])
        return {"data": expected_loglik(self.posterior, Y, data["obs"], P["mu"], P["S"], censor)}

    def add_to(self, F, t):
        return F + t["data"]
