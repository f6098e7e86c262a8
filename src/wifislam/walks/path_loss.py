"""Walks placed by a log-distance path-loss model with unknown access points (the phone start).

A floor's walks, each a dead-reckoned track placed roughly by WiFi similarity
(:func:`.vote.place_walks`), are moved as rigid bodies (a rotation about the walk's centroid
and a translation) so that one radio model explains every reading. Each access point ``j`` has an
unknown position ``a_j``, power ``P_j`` and path-loss exponent ``n_j``, and each walk ``w`` an
unknown reading offset ``b_w`` (its phone's gain, dB); scan ``i`` of walk ``w`` at ``x_i`` hears
``j`` at::

    r_ij = P_j + b_w - 10 n_j log10(|x_i - a_j|^2 + h^2) / 2 + e_ij

the log-distance path-loss model (T. S. Rappaport, *Wireless Communications*, 2nd ed., 2002,
section 4.9; indoor exponents ~1.6-3.5), with ``h`` the height difference of phone and AP, so
that a scan under an AP does not hear it at infinite power. The offsets have a prior
``N(0, OFFSET_SD^2)``: the readings come levelled walk by walk (each walk's median heard reading
moved to the floor's), which takes out a phone's gain but also a walk's share of loud places;
the offsets take up the difference (phones differ in gain by several dB: J. Park, D. Curtis,
S. Teller and J. Ledlie, "Implications of device diversity for organic localization", INFOCOM
2011). The exponents have a prior
``N(exponent, EXPONENT_SD^2)``; the data determine them, because the walks' lengths are fixed
by their PDR (one exponent for all APs left the ILC F5 map 1.6x too large, rigid ATE 43 m
against 30 m with one per AP; the similarity ATE was the same). Solving for the AP parameters and
the unknown positions together from signal strengths alone is EZ's idea (K. Chintalapudi, A.
Padmanabha Iyer and V. N. Padmanabhan, "Indoor localization without the pain", MobiCom 2010); here
the unknowns are only the walks' poses (their shapes come from the PDR), so the problem is small
and well posed.

Unlike the similarity of two scans, which says only that two places are alike, the model ties
every pair of walks that hear a common AP at any distance, and it **pushes unlike places apart**:
a scan that does *not* hear an AP which the model says is loud there costs
``w softplus((r_pred - tau) / s) s`` (``tau``: the quiet end of the readings, their 2nd
percentile plus ``miss_margin_db``; ``s`` = 3 dB; ``w`` = ``miss_weight``), a smooth hinge that
is ~0 where the AP is predicted below the detection level.

Cost: the heard readings' residuals are robust (``soft_l1`` with ``noise_db``: shadowing is
heavy-tailed), the walks' poses have priors (rotation sd ``rotation_sd`` about the start, centroid
sd ``start_sd`` m about the start; the walk with the most scans, or ``anchor``, is held at its
start: the gauge). Solved by :func:`scipy.optimize.least_squares` (trust region, sparse Jacobian
in closed form, LSMR). APs heard in fewer than ``min_scans`` scans or by a single walk say nothing
about where walks are relative to each other and are left out.

``exponent``, ``h`` and the weights are physical settings, not fitted to any floor
(``exponent`` 3, sd 1: a mall or office floor with walls; ``height`` 2 m; ``noise_db`` 6:
log-normal shadowing ~3-14 dB). On ILC F4 and F5 the fitted exponents come out at a median 1.7.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import sparse
from scipy.special import expit

from .._parts import in_parts
from ..errors import WifiSlamError
from .odometry import HEADING_OFFSET_SD

__all__ = ["PathLossPlacement", "place_by_path_loss", "EXPONENT", "HEIGHT_M", "NOISE_DB",
           "MISS_WEIGHT", "OFFSET_SD", "ROTATION_SD"]

#: path-loss exponent n
EXPONENT = 3.0
#: height difference h of phone and AP, m
HEIGHT_M = 2.0
#: scale of the robust loss on the heard readings, dB
NOISE_DB = 6.0
#: weight of a missed reading's hinge
MISS_WEIGHT = 1.0
#: sd of the prior on each AP's exponent about EXPONENT (the data fit them: the PDR fixes the
#: walks' lengths)
EXPONENT_SD = 1.0
#: sd of the prior on each walk's reading offset about 0, dB (phones differ by a constant, ~6 dB
#: between the two IPIN 2023 phone models; the readings come levelled by walk, so the offset
#: takes up what the levelling got wrong). Chosen on ILC F1, F2, F4 and F5 (docs/decisions.md)
OFFSET_SD = 6.0
_MISS_SOFTNESS_DB = 3.0
_GAUGE_SD = 1e-3  # the reference walk's rotation (rad) and centroid (m) about the start
#: a missed reading enters a round of the solver when predicted above tau minus this, dB
ACTIVE_BELOW_DB = 15.0
#: function evaluations per round
ROUND_EVALS = 25
#: sd of the prior on each walk's rotation about the start, rad: the odometry's heading-offset
#: prior (tighter ones, 0.15-0.3, were measured and not kept: ``docs/decisions.md``)
ROTATION_SD = HEADING_OFFSET_SD
#: function evaluations in all (two rounds of ROUND_EVALS; the placement's first solve). Chosen
#: on ILC F1, F2, F4 and F5 (``docs/decisions.md``, "The path-loss model solved twice")
MAX_EVALUATIONS = 50
#: function evaluations of the second solve (:func:`.placement.place_walks_for_fit`: the model
#: solved again, from its first solve's APs, once every walk has been re-placed on it). Chosen on
#: ILC F1, F2, F4 and F5 (``docs/decisions.md``, "The path-loss model solved twice")
AGAIN_EVALUATIONS = 25
#: at most this many missed readings per round (a fixed random subset beyond, weighted up so
#: that their cost is the same in expectation): memory ~60 bytes each in the Jacobian. Chosen on
#: ILC F1, F2 and F5 (``docs/decisions.md``, "The path-loss model's missed readings")
MAX_MISSES = 1_000_000
#: at most this many scans of a body score its poses in :func:`search_on_model` (its time)
SEARCH_SCANS = 40
_SPLIT_ROWS = 20_000  # readings from which their elementwise work is split over two threads
_LN10 = math.log(10.0)
_K_PER_N = 10.0 / (2.0 * _LN10)  # r = P - n _K_PER_N ln(d^2 + h^2)


@dataclasses.dataclass(frozen=True)
class PathLossPlacement:
    """The result of :func:`place_by_path_loss`.

    positions : (n, 2) the scans, metres; rotation : (W,) each walk's rotation (rad) about its
    centroid relative to the start; ap_positions : (A, 2), ap_power : (A,) dBm and ap_exponent :
    (A,) of the APs used (``ap_columns``: their columns of ``rssi``); exponent : the median of
    ``ap_exponent``; cost : the final cost; n_evaluations; walk_offset : (W,) each walk's
    reading offset ``b_w``, dB (on top of the levelling of the readings passed in); tau : the
    detection level of the missed readings' hinge, dB (NaN where no model was fitted).
    """

    positions: np.ndarray
    rotation: np.ndarray
    ap_positions: np.ndarray
    ap_power: np.ndarray
    ap_exponent: np.ndarray
    ap_columns: np.ndarray
    exponent: float
    cost: float
    n_evaluations: int
    walk_offset: np.ndarray
    tau: float = float("nan")


class _Problem:
    """Residuals and their sparse Jacobian; unknowns ``[theta (W), c (W, 2), a (A, 2), P (A),
    n (A), b (W)]`` (``n`` the APs' path-loss exponents, with a prior about ``exponent``; ``b``
    the walks' reading offsets, dB, prior sd ``offset_sd`` about 0); ``misses``: the (scan,
    AP) index arrays of the missed readings scored."""

    def __init__(self, R, X0, seg, ref, exponent, height, miss_weight, miss_margin_db,
                 rotation_sd, start_sd, misses, offset_sd=OFFSET_SD):
        self.seg, self.W, self.A = seg, int(seg.max()) + 1, R.shape[1]
        counts = np.bincount(seg, minlength=self.W).astype(float)
        self.c0 = (np.stack([np.bincount(seg, X0[:, k], self.W) for k in (0, 1)], 1)
                   / np.maximum(counts, 1.0)[:, None])
        self.Q = X0 - self.c0[seg]  # each walk's track about its centroid
        heard = np.isfinite(R)
        self.hi, self.hj = np.nonzero(heard)
        self.r = R[self.hi, self.hj]
        self.mi, self.mj = misses  # the missed readings (scan, AP) this round scores
        self.tau = float(np.percentile(self.r, 2.0)) + miss_margin_db
        self.n0 = exponent  # r = P - k ln(d^2 + h^2), k = 10 n / (2 ln 10)
        self.h2 = height * height
        self.miss_weight = miss_weight
        self.ref, self.rotation_sd, self.start_sd = ref, rotation_sd, start_sd
        self.offset_sd = offset_sd
        # the Jacobian's sparsity is fixed for a round: its column indices are built once, and
        # so are the readings' scans, APs, walks and track points (the heard readings first,
        # then the missed ones: one pass of elementwise work over both)
        self._indices = np.concatenate([self._columns(self.hi, self.hj).ravel(),
                                        self._columns(self.mi, self.mj).ravel(),
                                        self._prior_columns()])
        self._i = np.concatenate([self.hi, self.mi])
        self._j = np.concatenate([self.hj, self.mj])
        self._w = self.seg[self._i]
        self._q0, self._q1 = self.Q[self._i, 0], self.Q[self._i, 1]
        # the predictions at the last z of residuals(), for jacobian() at the same z (the
        # solver asks for both at every accepted point)
        self._last = None

    def split(self, z):
        W, A = self.W, self.A
        return (z[:W], z[W:3 * W].reshape(W, 2), z[3 * W:3 * W + 2 * A].reshape(A, 2),
                z[3 * W + 2 * A:3 * W + 3 * A], z[3 * W + 3 * A:3 * W + 4 * A], z[3 * W + 4 * A:])

    def positions(self, theta, c):
        cos, sin = np.cos(theta)[self.seg], np.sin(theta)[self.seg]
        q = self.Q
        return c[self.seg] + np.stack([cos * q[:, 0] - sin * q[:, 1],
                                       sin * q[:, 0] + cos * q[:, 1]], 1)

    def active_misses(self, z, below_db: float):
        """The (scan, AP) pairs not heard whose prediction at ``z`` is above ``tau - below_db``
        (the others' hinge and gradient are ~0), computed AP by AP."""
        theta, c, a, P, n, b = self.split(z)
        X = self.positions(theta, c)
        heard = np.zeros((X.shape[0], self.A), dtype=bool)
        heard[self.hi, self.hj] = True
        gain = b[self.seg]
        rows, cols = [], []
        for j in range(self.A):
            s = np.sum((X - a[j]) ** 2, 1) + self.h2
            i = np.flatnonzero((P[j] + gain - _K_PER_N * n[j] * np.log(s) > self.tau - below_db)
                               & ~heard[:, j])
            rows.append(i)
            cols.append(np.full(i.size, j, dtype=np.int64))
        return np.concatenate(rows), np.concatenate(cols)

    def _predictions(self, z):
        """``(pred, d0, d1, s, log s)`` of every reading scored (the heard ones, then the missed
        ones) at ``z``: the predicted reading, the scan's offset from its AP and ``s = |d|^2 +
        h^2``; kept for the next call at the same ``z``."""
        if self._last is not None and np.array_equal(self._last[0], z):
            return self._last[1]
        theta, c, a, P, n, b = self.split(z)
        X = self.positions(theta, c)
        out = np.empty((5, self._i.size))

        def rows(r):
            i, j = self._i[r], self._j[r]
            pred, d0, d1, s, log_s = out[:, r]
            np.subtract(X[:, 0][i], a[:, 0][j], out=d0)
            np.subtract(X[:, 1][i], a[:, 1][j], out=d1)
            np.add(d0 * d0 + d1 * d1, self.h2, out=s)
            np.log(s, out=log_s)
            np.subtract(P[j] + b[self._w[r]], _K_PER_N * n[j] * log_s, out=pred)

        in_parts(rows, self._i.size, split=self._i.size >= _SPLIT_ROWS)
        self._last = (np.array(z, copy=True), tuple(out))
        return self._last[1]

    def residuals(self, z):
        theta, c, a, P, n, b = self.split(z)
        pred = self._predictions(z)[0]
        heard = pred[:self.hi.size] - self.r
        pm = pred[self.hi.size:]
        miss = self.miss_weight * _MISS_SOFTNESS_DB * np.logaddexp(0.0, (pm - self.tau)
                                                                   / _MISS_SOFTNESS_DB)
        prior = np.concatenate([theta / self.rotation_sd, ((c - self.c0) / self.start_sd).ravel(),
                                [theta[self.ref] / _GAUGE_SD],
                                (c[self.ref] - self.c0[self.ref]) / _GAUGE_SD,
                                (n - self.n0) / EXPONENT_SD, b / self.offset_sd])
        return np.concatenate([heard, miss, prior])

    def _columns(self, i, j):
        """(m, 8) the unknowns a reading (i, j) depends on: its walk's theta and c, its AP's a,
        P and n, its walk's offset b."""
        w, W, A = self.seg[i], self.W, self.A
        return np.stack([w, W + 2 * w, W + 2 * w + 1, 3 * W + 2 * j, 3 * W + 2 * j + 1,
                         3 * W + 2 * A + j, 3 * W + 3 * A + j, 3 * W + 4 * A + w], 1)

    def _prior_columns(self):
        W, A = self.W, self.A
        return np.concatenate([np.arange(3 * W), [self.ref, W + 2 * self.ref, W + 2 * self.ref + 1],
                               3 * W + 3 * A + np.arange(A), 3 * W + 4 * A + np.arange(W)])

    def jacobian(self, z):
        theta, c, a, P, n, b = self.split(z)
        pred, d0, d1, s, log_s = self._predictions(z)
        m1, m2, W, A = self.hi.size, self.mi.size, self.W, self.A
        m = m1 + m2
        # f: d(residual) / d(prediction), 1 for a heard reading, the hinge's slope for a miss
        f = np.empty(m)
        f[:m1] = 1.0
        f[m1:] = self.miss_weight * expit((pred[m1:] - self.tau) / _MISS_SOFTNESS_DB)
        cos, sin = np.cos(theta), np.sin(theta)
        data = np.empty(8 * m + 4 * W + 3 + A)
        block = data[:8 * m].reshape(m, 8)

        def rows(r):
            # each reading's row: its walk's theta and c, its AP's a, P and n, its walk's
            # offset b (:meth:`_columns`); g = d residual / d x_i, and d residual / d theta =
            # g . dx/dtheta, dx/dtheta = (-sin q0 - cos q1, cos q0 - sin q1)
            fr, w, q0, q1 = f[r], self._w[r], self._q0[r], self._q1[r]
            k = fr * -2.0 * _K_PER_N * n[self._j[r]] / s[r]
            g0, g1 = k * d0[r], k * d1[r]
            cw, sw = cos[w], sin[w]
            np.stack([g0 * (-sw * q0 - cw * q1) + g1 * (cw * q0 - sw * q1), g0, g1, -g0, -g1, fr,
                      -fr * _K_PER_N * log_s[r], fr], 1, out=block[r])

        in_parts(rows, m, split=m >= _SPLIT_ROWS)
        data[8 * m:] = np.concatenate([np.full(W, 1.0 / self.rotation_sd),
                                       np.full(2 * W, 1.0 / self.start_sd),
                                       np.full(3, 1.0 / _GAUGE_SD), np.full(A, 1.0 / EXPONENT_SD),
                                       np.full(W, 1.0 / self.offset_sd)])
        # the readings' rows have 8 entries each, the priors' one: CSR built directly
        indptr = np.concatenate([8 * np.arange(m + 1), 8 * m + 1 + np.arange(4 * W + 3 + A)])
        return sparse.csr_matrix((data, self._indices, indptr),
                                 shape=(m + 4 * W + 3 + A, 4 * W + 4 * A))


def place_by_path_loss(rssi, X0, segment, *, exponent: float = EXPONENT,
                       height: float = HEIGHT_M, noise_db: float = NOISE_DB,
                       miss_weight: float = MISS_WEIGHT, miss_margin_db: float = 5.0,
                       rotation_sd: float = ROTATION_SD, start_sd: float = 50.0,
                       offset_sd: float = OFFSET_SD,
                       anchor: int | None = None, min_scans: int = 3,
                       max_iter: int = MAX_EVALUATIONS, steps=None, radio=None,
                       step: str = "path_loss") -> PathLossPlacement:
    """Move each walk of ``X0`` rigidly so that one path-loss model explains all the readings.

    Parameters
    ----------
    rssi : (n, p) array
        dBm, NaN = not heard, each walk levelled to a common median (phones differ by a constant).
    X0 : (n, 2) array
        The starting map, metres: every walk's PDR track placed (:func:`.vote.place_walks`).
    segment : (n,) int array
        The walk of each scan, 0 .. W - 1.
    exponent, height, noise_db, miss_weight, miss_margin_db
        The radio model and its cost (module docstring).
    rotation_sd, start_sd : float
        Priors of each walk's rotation (rad, :data:`ROTATION_SD`) and centroid (m) about the
        start.
    offset_sd : float
        Prior sd of each walk's reading offset ``b_w`` about 0, dB (a tiny value, e.g. 1e-6,
        holds every offset at 0).
    anchor : int, optional
        The walk held fixed (default: the one with the most scans).
    min_scans : int
        An AP is used when heard in at least this many scans, by at least two walks.
    max_iter : int
        Function evaluations of the solver in all (:data:`MAX_EVALUATIONS`).
    steps : :class:`~.steps.Steps`, optional
        Where the solver's state is recorded after each round (step ``step``), and resumed
        from when it holds one: the same result as an uninterrupted solve.
    radio : PathLossPlacement, optional
        An earlier fit of the same readings (the same ``ap_columns``) whose APs (positions,
        powers, exponents) and walks' reading offsets start the solve, instead of each AP at
        the centroid of its loudest scans; the walks start at ``X0`` as always.
    step : str
        The name of the solve's record in ``steps``.

    Returns
    -------
    PathLossPlacement
    """
    from scipy.optimize import least_squares

    R = np.asarray(rssi, dtype=np.float64)
    X0 = np.asarray(X0, dtype=np.float64)
    seg = np.asarray(segment).reshape(-1).astype(np.int64)
    n = R.shape[0]
    if X0.shape != (n, 2) or seg.shape != (n,) or not np.isfinite(X0).all():
        raise WifiSlamError(f"place_by_path_loss: expected finite X0 ({n}, 2) and segment ({n},),"
                            f" got {X0.shape} and {seg.shape}")
    for name, value, unit in (("offset_sd", offset_sd, "dB"), ("rotation_sd", rotation_sd, "rad"),
                              ("start_sd", start_sd, "m")):
        if not value > 0:
            raise WifiSlamError(f"place_by_path_loss: {name} must be > 0 {unit}, got {value!r}")
    W = int(seg.max()) + 1 if n else 0
    use = _used_aps(R, seg, W, min_scans)
    if W < 2 or use.size == 0:
        return PathLossPlacement(X0.copy(), np.zeros(W), np.zeros((0, 2)), np.zeros(0),
                                 np.zeros(0), use, float(exponent), 0.0, 0, np.zeros(W))
    R = R[:, use]
    ref = int(np.argmax(np.bincount(seg, minlength=W))) if anchor is None else int(anchor)
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    prob = _Problem(R, X0, seg, ref, float(exponent), float(height), float(miss_weight),
                    float(miss_margin_db), float(rotation_sd), float(start_sd), none,
                    float(offset_sd))
    if radio is not None and not (np.array_equal(radio.ap_columns, use)
                                  and radio.walk_offset.shape == (W,)):
        raise WifiSlamError("place_by_path_loss: radio is a fit of other APs or walks "
                            f"({radio.ap_columns.size} APs, {radio.walk_offset.size} walks; "
                            f"these readings: {use.size}, {W})")
    z = _start(prob, R, X0, float(exponent), radio)
    # the missed readings that matter are those the model predicts loud: solve in rounds of
    # ROUND_EVALS evaluations, each on the misses predicted above tau - ACTIVE_BELOW_DB at its
    # start (below that a miss's hinge is < 0.02 dB with a gradient < 0.007; ILC F4: 57 % of the
    # misses are active, ATE 0.37 of nil as with all of them, in 2/3 of the time)
    used, cost, finished = 0, float("nan"), False
    saved = steps.get(step) if steps is not None else None
    if saved is not None and saved["z"].shape == z.shape:
        z, used, cost, finished = (saved["z"].copy(), int(saved["used"]), float(saved["cost"]),
                                   bool(saved["finished"]))
    while used < int(max_iter) and not finished:
        misses, weight = _round_misses(prob, z, float(miss_weight))
        prob = _Problem(R, X0, seg, ref, float(exponent), float(height), weight,
                        float(miss_margin_db), float(rotation_sd), float(start_sd), misses,
                        float(offset_sd))
        res = least_squares(prob.residuals, z, jac=prob.jacobian, method="trf", loss="soft_l1",
                            f_scale=float(noise_db), x_scale="jac", tr_solver="lsmr",
                            max_nfev=min(ROUND_EVALS, int(max_iter) - used))
        used += int(res.nfev)
        moved = float(np.max(np.abs(res.x[:3 * W] - z[:3 * W]))) if W else 0.0
        z, cost = res.x, float(res.cost)
        finished = bool(res.status > 0 and moved < 1e-3)  # converged on this set, walks at rest
        if steps is not None:
            steps.record(step, z=z, used=used, cost=cost, finished=finished)
    theta, c, a, P, n, b = prob.split(z)
    if not np.isfinite(z).all():
        raise WifiSlamError("place_by_path_loss: the solver returned non-finite values")
    return PathLossPlacement(prob.positions(theta, c), theta.copy(), a.copy(), P.copy(),
                             n.copy(), use, float(np.median(n)), cost, used, b.copy(), prob.tau)


def _used_aps(R, seg, W: int, min_scans: int) -> np.ndarray:
    """The columns of ``R`` (n, p) the model uses: APs heard in at least ``min_scans`` scans, by at
    least two of the ``W`` walks (``seg`` (n,))."""
    heard = np.isfinite(R)
    walks_heard = np.zeros((W, R.shape[1]), dtype=bool)
    for w in range(W):
        walks_heard[w] = heard[seg == w].any(0)
    return np.flatnonzero((heard.sum(0) >= min_scans) & (walks_heard.sum(0) >= 2))


def _start(prob: _Problem, R, X0, exponent: float, radio=None) -> np.ndarray:
    """The unknowns at the start: every walk where ``X0`` has it, each AP at the power-weighted
    centroid of the scans that hear it, with the power that explains its loudest reading a few
    metres away, the exponents at ``exponent``, the offsets at 0; or the APs and offsets of
    ``radio`` (a :class:`PathLossPlacement` of the same APs and walks)."""
    W = prob.W
    if radio is not None:
        return np.concatenate([np.zeros(W), prob.c0.ravel(), radio.ap_positions.ravel(),
                               radio.ap_power, radio.ap_exponent, radio.walk_offset])
    w8 = np.where(np.isfinite(R), 10.0 ** ((R - np.nanmax(R, 0)) / 10.0), 0.0)
    a0 = (w8.T @ X0) / w8.sum(0)[:, None]
    p0 = np.nanmax(R, 0) + _K_PER_N * exponent * math.log(9.0 + prob.h2)
    return np.concatenate([np.zeros(W), prob.c0.ravel(), a0.ravel(), p0,
                           np.full(R.shape[1], exponent), np.zeros(W)])


def _round_misses(prob: _Problem, z, miss_weight: float):
    """``((scan, AP) index arrays, weight)`` of the missed readings a round scores: those active
    at ``z`` (none when ``miss_weight`` is 0), at most :data:`MAX_MISSES` (a fixed random subset
    beyond, its weight raised to the same cost in expectation)."""
    if not miss_weight > 0:
        return (np.zeros(0, np.int64), np.zeros(0, np.int64)), miss_weight
    misses = prob.active_misses(z, ACTIVE_BELOW_DB)
    if misses[0].size > MAX_MISSES:
        keep = np.sort(np.random.default_rng(0).choice(misses[0].size, MAX_MISSES,
                                                       replace=False))
        miss_weight *= math.sqrt(misses[0].size / MAX_MISSES)
        misses = (misses[0][keep], misses[1][keep])
    return misses, miss_weight


def search_on_model(fit: PathLossPlacement, rssi, Y, *, noise_db: float = NOISE_DB,
                    miss_weight: float = MISS_WEIGHT, height: float = HEIGHT_M,
                    margin: float = 20.0, step: float = 4.0, with_costs: bool = False):
    """The translation (2,) that puts the rigid body ``Y`` (m, 2) (scans of walks the model did
    not fit, their shape as given) where the fitted radio model ``fit`` explains its readings
    ``rssi`` (m, p; levelled as the model's were, NaN = not heard) best: a grid search of step
    ``step`` m over the extent of the model's scans widened by ``margin`` m, then 1 m about the
    best.
    The cost is the model's (the heard readings' ``soft_l1`` at ``noise_db``, the missed ones'
    hinge above the fit's ``tau``), with the body's own reading offset (the median residual), on at most
    ``SEARCH_SCANS`` of its scans (evenly spaced). ``margin`` is a prior, not a search detail:
    a body that hears the model's APs only weakly is pushed away from them as far as the box
    allows (ILC F2's radio-apart session lands at its corner; ``docs/decisions.md``).
    ``with_costs``: return ``(translation, its cost, the cost where the body is)`` instead (the
    grid need not hold the body's own place, so the first cost may be the higher)."""
    Y = np.asarray(Y, float)
    R = np.asarray(rssi, float)[:, fit.ap_columns]
    if Y.shape[0] > SEARCH_SCANS:  # evenly spaced scans of the body: the cost's time bounded
        pick = np.linspace(0, Y.shape[0] - 1, SEARCH_SCANS).round().astype(int)
        Y, R = Y[pick], R[pick]
    a, P, n, tau = fit.ap_positions, fit.ap_power, fit.ap_exponent, fit.tau
    h2, f2 = height * height, noise_db * noise_db
    lo = fit.positions.min(0) - margin - Y.mean(0)
    hi = fit.positions.max(0) + margin - Y.mean(0)
    # an AP the body does not hear and that the model puts below tau - ACTIVE_BELOW_DB wherever
    # the body may go costs nothing (as the solver's inactive misses): left out of the search
    box_lo, box_hi = Y.min(0) + lo - step, Y.max(0) + hi + step
    near = np.sum((a - np.clip(a, box_lo, box_hi)) ** 2, axis=1) + h2
    keep = np.isfinite(R).any(0) | (P - _K_PER_N * n * np.log(near) > tau - ACTIVE_BELOW_DB)
    R, a, P, n = R[:, keep], a[keep], P[keep], n[keep]
    heard = np.isfinite(R)

    def cost(t):
        d2 = np.sum((Y[:, None, :] + t - a[None]) ** 2, axis=-1) + h2
        pred = P[None] - _K_PER_N * n[None] * np.log(d2)
        e = np.where(heard, pred - np.nan_to_num(R), 0.0)
        b = -float(np.median(e[heard])) if heard.any() else 0.0
        e = np.where(heard, e + b, 0.0)
        m = np.where(heard, 0.0, miss_weight * _MISS_SOFTNESS_DB
                     * np.logaddexp(0.0, (pred + b - tau) / _MISS_SOFTNESS_DB))
        return float(np.sum(np.sqrt(1.0 + (e * e + m * m) / f2) - 1.0))

    grid = [np.array([x, y]) for x in np.arange(lo[0], hi[0] + step, step)
            for y in np.arange(lo[1], hi[1] + step, step)]
    best = min(grid, key=cost)
    fine = [best + np.array([dx, dy]) for dx in np.arange(-step, step + 1.0, 1.0)
            for dy in np.arange(-step, step + 1.0, 1.0)]
    t = min(fine, key=cost)
    return (t, cost(t), cost(np.zeros(2))) if with_costs else t
