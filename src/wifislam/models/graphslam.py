"""A pose-graph baseline: PDR walks joined by WiFi loop closures (method ``graphslam``).

The standard alternative to a latent-variable model when the phone also logs its inertial streams:
WiFi GraphSLAM (J. Huang, D. Millman, M. Quigley, D. Stavens, S. Thrun and A. Aggarwal,
"Efficient, generalized indoor WiFi GraphSLAM", ICRA 2011), in the simple form used as a baseline
here. Huang et al. build a pose graph whose odometry edges come from dead reckoning and whose
WiFi edges join poses with similar signal strength, and solve it by least squares. This module
keeps every walk's dead-reckoned track as it is, up to a per-walk pose (a rotation and a
translation, a step factor and a slow heading drift):

* **walk poses.** A walk ``w``'s pedestrian dead reckoning (:mod:`wifislam.data.pdr`, through
  :meth:`.odometry.Odometry.from_trace`) gives its displacements ``d_i`` between consecutive scans.
  Its scans are placed at::

      x_i = t_w + s_w sum_{k <= i, k in w} R(theta_w + omega_w tau_k) d_k

  with ``theta_w`` the walk's rotation, ``t_w`` its translation (the position of its first scan),
  ``s_w`` its step-length factor (``step_scale=True``; ``log s_w = r_w - mean_v r_v``, prior
  ``r_w ~ N(0, STEP_SCALE_SD^2)``: the factors' geometric mean is 1, so the map has the PDR's
  scale, as in the DGLVM's odometry prior; with free factors the closures, whose scans are in
  truth a metre or two apart, pulled every walk smaller, to a median 0.89 on the IPIN logs; with
  two or more anchors, which give the scale, the factors are free) and ``omega_w`` an optional
  heading drift (``heading_drift=True``; rad/s, prior
  ``N(0, HEADING_DRIFT_SD^2)``, ``tau_k`` as in :mod:`.odometry`: seconds from the walk's midpoint).
  With neither option a walk is rigid. ``theta_w - theta_anchor ~ N(0, HEADING_OFFSET_SD^2)``
  (the PDR headings are all in the magnetic frame, so walks need only small rotations relative to
  each other); ``t_w`` has a broad prior (sd :data:`~.odometry.START_SD`) about its starting
  value, which only keeps a walk without closures where it started. The walk with the most scans
  (the reference walk, ``anchor_walk_``) carries the **gauge prior** (sd :data:`GAUGE_SD` on
  its rotation and translation about their starting values): it fixes the frame the problem
  cannot see.
* **WiFi loop closures** (:func:`wifi_closures`). Two scans of different walks (and, with
  ``within_walk_gap_s``, of one walk at least that many seconds apart) are a closure when they are
  **mutual nearest neighbours** in signal space: each is among the ``closure_neighbors`` most
  similar of all the scans the other may close with (``closure_scope="global"``; or, with
  ``"walk_pairs"``, of the scans of the other's walk). Similarity is offset-invariant: every
  walk's readings are shifted so that its median heard reading is the common median (two phone
  models differ by ~6 dB), then compared by the weighted Jaccard similarity of
  :func:`.odometry.signal_similarity`. A pair needs at least ``min_common_aps`` APs heard in both
  scans, and a similarity at least the ``closure_quantile`` of all the candidate pairs'.
* **Robust least squares.** A closure ``c = (i, j)`` costs ``rho(q_c)`` of its squared
  standardised distance ``q_c = |x_i - x_j|^2 / closure_sd^2``, with ``rho`` the ``loss`` of
  :func:`scipy.optimize.least_squares` (same names and formulas; ``"cauchy"``, ``log(1 + q)``, by
  default: a false closure a few ``closure_sd`` long stops pulling); the priors cost their
  standardised squares. The robust loss acts on the distance, not on each coordinate (so the
  result does not depend on the map's rotation): each closure is the 2-vector residual
  ``(x_i - x_j) / closure_sd * sqrt(rho(q_c) / q_c)``, whose square is ``rho(q_c)``, and
  ``least_squares`` (trust-region reflective, Jacobian in closed form) minimises the plain sum of
  squares. (With the scalar distance as residual and ``least_squares``' own ``loss``, the solver
  crawled for hundreds of evaluations: a residual that stays non-zero at the optimum.)
* **Anchors** (``fit(trace, anchors=...)``, :class:`~wifislam.data.anchors.Anchors`: a few
  known positions, each tied to the scan of its walk nearest in time by
  :meth:`~wifislam.data.anchors.Anchors.match`). As in the DGLVM's odometry model, anchor ``a``
  at scan ``i`` adds the 2-vector residual ``(x_i - a) / ANCHOR_SD`` (:data:`~.odometry.ANCHOR_SD`,
  1 m), a plain square, **not robustified**: anchors are few and chosen by the user, and with one
  or two of them nothing else fixes the frame, so there is no redundancy a robust loss could use
  to discount a wrong one (it would only make the frame's cost non-convex); a wrong anchor pulls
  the map, as it does the DGLVM's. One anchor drops the gauge prior on the reference walk's
  translation, two or more its rotation too (the map's frame is then the anchors', the
  building's; the walks' heading offsets keep their prior relative to the reference walk, and a
  walk with no closure keeps its broad prior about its start). The start is moved onto the
  anchors first (:func:`.odometry.align_to_anchors`: translated onto one anchor, or the rigid
  least-squares fit of the anchored scans onto two or more, Umeyama 1991).
* **Initialisation** (``init="path_loss"``, the default; :mod:`.placement`, the same start as
  the DGLVM's odometry prior): :func:`.odometry.place_walks` (each walk's PDR track rotated
  and translated onto the walks already placed by a kernel vote over its matches), then, unless
  that joined every walk, every walk moved rigidly so that one log-distance path-loss model with
  unknown APs explains all the readings, the missed ones included (:mod:`.path_loss`): on
  floors whose walks share few places the vote misplaces most walks, and the radio model ties
  walks that hear the same APs at any distance. ``init="place_walks"``: the vote alone; or,
  with ``init`` an (n, 2) array, each walk's track rigidly fitted to those positions; with
  anchors, then moved onto them.

* **Flexible walks** (``odometry_noise``, default :data:`ODOMETRY_NOISE` = 1; None: rigid walks
  only). The walk poses cannot undo the PDR's errors *within* a walk (a heading error that comes
  and goes, a stretch of short steps). A second stage therefore gives every scan its own position,
  tied to the previous scan of its walk by an **odometry edge** (Huang et al.'s graph: the fitted
  step ``s_w R(theta_w + omega_w tau_i) d_i`` with the PDR's own variance of that displacement,
  :func:`wifislam.data.pdr.displacements_at`, times ``odometry_noise``), the same robust closures
  and anchors, started from the first stage's map (:func:`.pose_graph.relax_walks`; sparse, O(n)
  per iteration). The walk parameters (``heading_offset_``, ``step_scale_``, ...) are the first
  stage's.

After the fit, a closure is **accepted** when its placed scans are at most
:data:`ACCEPT_SDS` ``closure_sd`` apart (where the Cauchy weight has fallen to 1/5). The walks
with accepted closures between them form connected components; the largest (by scans) is the
main map, and a walk is **joined** (``joined_``) when it is in it (a walk with no accepted closure
is a component of its own, joined only when nothing else is larger).

The defaults were chosen on simulated floors only, never on the real phone traces
(``benchmarks/graphslam_maps.py --simulated``: :func:`wifislam.data.simulator.simulate` with
``imu=True``, walkers at 1 m/s, a device offset per walk, 3 seeds; scenarios ``loops``: 6 walks
that overlap a lot on two loop floors, ``mall``: 12 short walks on a 60 x 40 m grid, ``noisy-mall``:
20 shorter walks on a 120 x 80 m grid with a harsh radio map). Median ATE after a similarity
transform, defaults: 0.84 / 1.47 / 15.7 m (loops / mall / noisy mall; the starting placement:
2.1 / 5.2 / 18.7 m). ``closure_quantile=0`` (every mutual-neighbour pair): 0.5 gave 0.96 / 2.12 /
18.6 m. The Cauchy loss: ``soft_l1`` and ``linear`` are as good where closures are right, worse
on the noisy mall (16.7, 17.7 m). ``heading_drift=True``: 1.12 / 1.49 / 15.7 m without;
``step_scale``: 1.45 / 1.97 / 15.6 m without. ``closure_scope="global"``: per pair of walks the
loop floors' maps are a little better (0.70 m), but where most walk pairs share no place every
pair still gets its "closures", most of them false, and the walks are pulled into one blob
(6.9 m on the mall, 30.7 m on the noisy mall). ``closure_neighbors=2``, ``closure_sd=2`` m and
``min_common_aps=3``: the alternatives tried (1 or 3; 1, 3 or 5 m; 5) were within ~0.1 m on the
first two scenarios and no better on the third (3 neighbours: 18.3 m; 1 m: 19.2 m; 3-5 m:
15.0-15.4 m, kept at 2 m).
Rechecked with the PDR's cadence term and the path-loss start (defaults 0.88 / 1.71 / 14.4 m, the
similarity vote 2.09 / 4.67 / 18.1 m): 3 neighbours 0.79 / 1.54 / 19.0 m, still worse on the
noisy mall (on the IPIN logs it gave 1.19 m against 1.55 m: not chosen there); closures within a
walk (``within_walk_gap_s`` 30 or 60 s) change nothing on these floors, whose walks do not come
back to a place, and not on walks that do (``benchmarks/graphslam_maps.py`` scenario
``revisits``: 1.58 m against 1.56 m); on IPIN, 60 s gave 1.30 m, better on 3 routes and worse on
3: not the default.
**The flexible walks** (``odometry_noise``) and the centred step factors, on the same simulated
floors (loops / mall / noisy mall / revisits; median ATE after a similarity, then after a rigid
transform): rigid walks (``None``) 0.88 / 1.72 / 14.1 / 1.57 m and 1.32 / 1.83 / 14.2 / 2.53 m;
**1** (the default) 0.68 / 1.67 / 14.2 / 0.63 m and 0.98 / 1.72 / 14.2 / 1.71 m; 4: 0.58 / 1.59 /
14.3 / 0.47 m and 0.79 / 1.60 / 14.4 / 1.41 m; 8: 0.58 / 1.58 / 14.1 / 0.47 m and 0.68 / 1.59 /
14.6 / 1.20 m (2: between 1 and 4; 16: mixed, worse than 8 but for the mall's similarity ATE). With
free step factors (before they were centred) the rigid ATE of 4 was worse than that of 1 on three
of the four floors: the maps shrank. The simulated floors alone would take 4-8: their closures are
all true (of the accepted closures, the share whose scans are truly within 5 m of each other is
1.00), and the looser the odometry edges, the more the walks follow them; on the noisy mall, whose
closures are 0.88-0.91 true, 1, 4 and 8 are within 0.2 m of each other after a similarity and 0.4 m
after a rigid transform. The default is nevertheless **1**, the PDR's own displacement variance
(its noise model, fitted on the ILC F4 walks) with no factor: on the IPIN logs, the real walks
these settings are for, every larger value was worse (similarity / rigid ATE, median over the 7
routes: 1.03 / 1.30 m with 1, 1.15 / 1.38 m with 2, 1.31 / 1.43 m with 4, 1.49 / 1.84 m with 8,
1.77 / 2.52 m with 16; rigid walks 1.55 / 1.57 m). That is a choice informed by the IPIN
development logs (as the DGLVM's ``odometry_noise`` is); the held-out phone data scores it. The
flexible walks shift the balance of the other settings a little (measured with free step factors):
on the noisy mall a closure quantile of 0.5 or 0.8 gave 9.6 / 9.3 m against 14.5 m, but 0.85 / 2.09
/ 0.82 m and 1.31 / 4.23 / 1.20 m on the other three (not changed); 3 closure neighbours 0.61 /
1.44 / 19.0 / 0.50 m (still worse on the noisy mall).

**New scans** (:meth:`GraphSLAM.transform`, :meth:`~.base.LatentModel.localize`) are first
placed by WiFi alone: the similarity-weighted mean of the map positions of their ``n_neighbors``
most similar training scans (the same levelled similarity; a new walk is levelled to the training
median), with the weighted spread of those positions as the variance. **A new walk with inertial
streams** (``localize_pdr=True``, the default) is then placed by its own PDR track, as a walk of
the pose graph is: the track's rotation, translation and step factor (prior at the training
walks' median factor, sd 10 %) robustly fitted to its scans' WiFi placements (:func:`place_track`:
Cauchy IRLS, each placement trusted to ``closure_sd`` plus its own spread), the variance from the
residuals. A walk without inertial streams, whose PDR fails, or with fewer than
:data:`MIN_TRACK_SCANS` WiFi-placed scans keeps the WiFi placements. ``localize`` then follows the
package's protocol (the nearest training scan; its ground truth where the model has it). The
step factor's freedom matters: the held-out simulated walks' PDR tracks below are 0.85-1.14 times
the true length, and a rigid fit alone placed 4 of the 6 worse than WiFi did. Measured on simulated
floors only while building it (5 walks round the default loop, seeds 0-2, walk 2 or 4 held out,
the others fitted; a one-off check, not a benchmark script): mean error after the training map's
rigid alignment 0.57-1.41 m with the PDR track against 0.91-3.38 m by WiFi alone (seed 0, walk
4 is ``tests/models/test_graphslam.py``'s case: 0.66 against 0.93 m). On IPIN (each repetition
left out in turn, ``benchmarks/graphslam_maps.py --leave-one-out``): median per-walk mean error
1.99 m against 3.24 m (on the map with rigid walks: 1.90 against 3.23 m).

Cost: O(n^2 p) for the similarities (one n x n matrix), then a few Gauss-Newton steps on
``5 W`` unknowns and, for the flexible walks, 5-15 sparse ones on ``2 n`` (under a second for
n ~ 300, W = 4; ~10-20 s for the ILC floors, n ~ 400-600 with ~2,000 APs, W = 26-42, plus the
path-loss start's 60-80 s).

The map is in metres (``latent_mean_`` (n, 2)), in the frame of the reference walk's PDR
(``anchor_walk_``, the walk with the most scans: magnetic east-north, rotated by its gauge), or,
with anchors, in the anchors' (building) frame; the metric weights are ones.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from .base import LatentModel, PreparedData
from .closures import ACCEPT_SDS, CLOSURE_SD, levelled_dbm, walk_components, wifi_closures
from .fit_records import FitResult
from .odometry import (ANCHOR_SD, HEADING_DRIFT_SD, HEADING_OFFSET_SD, START_SD, STEP_SCALE_SD,
                       Odometry, align_to_anchors, previous_scan, signal_similarity)
from .placement import PLACEMENTS, place_walks_for_fit
from .pose_graph import (GAUGE_SD, LOSSES, closure_terms, relax_walks, robust_factor,
                         robust_loss)
from .stages import stage

__all__ = ["GraphSLAM", "solve_walk_graph", "refine_placement", "WalkGraphSolution",
           "wifi_closures", "levelled_dbm",
           "walk_components", "robust_loss",
           "robust_factor", "place_track", "pdr_at_scans", "GAUGE_SD", "ACCEPT_SDS", "LOSSES",
           "MIN_TRACK_SCANS"]

#: smallest variance of a new scan's placement, m^2
VAR_FLOOR = 0.01
#: the default ``odometry_noise``: the flexible walks' odometry edges have the PDR's own
#: displacement variances (:func:`wifislam.data.pdr.displacements_at`, chosen on ILC F4), unscaled
ODOMETRY_NOISE = 1.0
#: relative tolerances of the solver (the cost's last digits creep on for hundreds of
#: evaluations with distance residuals, with no visible change in the map)
FTOL = 1e-6
#: the walk-pose parameters, in their column order (per walk)
_PARAMS = ("theta", "tx", "ty", "log_scale", "drift")


# ----------------------------------------------------------------------------- the pose graph

class _Graph:
    """Scan positions from walk poses, and the residuals of the pose graph."""

    def __init__(self, odo: Odometry, pairs, anchor, start, closure_sd, step_scale, drift,
                 loss="cauchy"):
        """``anchor``: the reference walk (the gauge prior's); the anchors (known positions) are
        ``odo``'s (:meth:`.odometry.Odometry.with_anchors`)."""
        self.loss = loss
        self.seg = np.asarray(odo.segment)
        self.n = self.seg.shape[0]
        self.W = int(self.seg.max()) + 1
        self.first = previous_scan(self.seg) < 0
        self.d = np.where(self.first[:, None], 0.0, np.asarray(odo.displacements, float))
        t = np.asarray(odo.times, float)
        tau = np.zeros(self.n)
        for s in np.unique(self.seg):
            rows = self.seg == s
            tau[rows] = t[rows] - 0.5 * (t[rows].min() + t[rows].max())
        self.tau = tau
        self.order = np.lexsort((np.arange(self.n), self.seg))  # walk by walk, array order within
        self.pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        self.anchor = int(anchor)
        self.start = np.asarray(start, float)  # (W, 5) starting values
        self.sd = float(closure_sd)
        free = [True, True, True, bool(step_scale), bool(drift)]
        self.free = np.array(free)
        self.walks_present = np.isin(np.arange(self.W), self.seg)
        k = odo.n_anchors
        self.anchor_index = (np.zeros(0, np.int64) if not k else np.asarray(odo.anchor_index))
        self.anchor_xy = np.zeros((0, 2)) if not k else np.asarray(odo.anchor_xy, float)
        # the gauge prior on the reference walk's (rotation, tx, ty): one anchor fixes the
        # translation, two the rotation too
        self.gauge = np.array([k < 2, k < 1, k < 1])
        # the step factors' geometric mean is 1 (the map has the PDR's scale) unless two or more
        # anchors give the scale
        self.centre = bool(step_scale) and k < 2

    # parameter vector <-> (W, 5) table
    def pack(self, table):
        return np.asarray(table, float)[:, self.free].reshape(-1)

    def unpack(self, z):
        table = self.start.copy()
        table[:, self.free] = np.asarray(z, float).reshape(self.W, int(self.free.sum()))
        return table

    def _walk_sums(self, values):
        """(n, ...) cumulative sums of ``values`` over each walk's scans up to each scan."""
        o = self.order
        v = values[o]
        cum = np.cumsum(v, axis=0)
        ws = self.seg[o]
        starts = np.flatnonzero(np.r_[True, ws[1:] != ws[:-1]])
        base = np.repeat(cum[starts] - v[starts], np.diff(np.r_[starts, len(o)]), axis=0)
        out = np.empty_like(v)
        out[o] = cum - base
        return out

    def log_scales(self, table):
        """(W,) each walk's log step factor: the raw ``log_scale`` column, centred over the walks
        (geometric mean 1) when ``centre``."""
        ls = np.asarray(table, float)[:, 3]
        if not self.centre:
            return ls
        return ls - ls[self.walks_present].mean()

    def _tracks(self, table):
        """(X (n, 2), C (n, 2), D (n, 2)): the placed scans; each walk's rotated, unscaled
        cumulative steps ``C_i = sum_k R(phi_k) d_k``; and ``D_i = sum_k tau_k R(phi_k) d_k``."""
        th, tx, ty, _, om = (table[:, k] for k in range(5))
        ls = self.log_scales(table)
        w = self.seg
        phi = th[w] + om[w] * self.tau
        c, s = np.cos(phi), np.sin(phi)
        rot = np.c_[c * self.d[:, 0] - s * self.d[:, 1], s * self.d[:, 0] + c * self.d[:, 1]]
        C = self._walk_sums(rot)
        D = self._walk_sums(self.tau[:, None] * rot) if self.free[4] else np.zeros_like(C)
        X = np.exp(ls[w])[:, None] * C + np.c_[tx, ty][w]
        return X, C, D

    def positions(self, table):
        return self._tracks(table)[0]

    def closure_distances(self, X):
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        return np.linalg.norm(X[i] - X[j], axis=1)

    def _priors(self, table):
        th, tx, ty, ls, om = (table[:, k] for k in range(5))
        a = self.anchor
        pri = [(th - th[a]) / HEADING_OFFSET_SD,
               (tx - self.start[:, 1]) / START_SD, (ty - self.start[:, 2]) / START_SD]
        if self.free[3]:
            pri.append(ls / STEP_SCALE_SD)
        if self.free[4]:
            pri.append(om / HEADING_DRIFT_SD)
        gauge = np.array([th[a] - self.start[a, 0], tx[a] - self.start[a, 1],
                          ty[a] - self.start[a, 2]]) / GAUGE_SD
        return np.concatenate(pri + [gauge[self.gauge]])

    def _anchors(self, X):
        """(k, 2) the anchors' residuals ``(X_a - a) / ANCHOR_SD`` (plain squares: see the
        module docstring, "Anchors")."""
        return (X[self.anchor_index] - self.anchor_xy) / ANCHOR_SD

    def residuals(self, z):
        """Closures (2 m), anchors (2 k), priors and gauge, in that order."""
        table = self.unpack(z)
        X = self.positions(table)
        close = closure_terms(X, self.pairs, self.sd, self.loss)[0]
        return np.concatenate([close.reshape(-1), self._anchors(X).reshape(-1),
                               self._priors(table)])

    def cost_terms(self, z) -> dict:
        """The cost (half the sum of squares) split into closures, anchors and priors."""
        r = self.residuals(z)
        m = 2 * self.pairs.shape[0]
        a = m + 2 * self.anchor_index.shape[0]
        return {"closures": 0.5 * float(r[:m] @ r[:m]), "anchors": 0.5 * float(r[m:a] @ r[m:a]),
                "priors": 0.5 * float(r[a:] @ r[a:])}

    def jacobian(self, z):
        """The residuals' Jacobian (dense), in closed form."""
        table = self.unpack(z)
        X, C, D = self._tracks(table)
        w = self.seg
        scale = np.exp(self.log_scales(table))[w][:, None]
        perp = lambda v: np.c_[-v[:, 1], v[:, 0]]  # noqa: E731  d R(phi) / d phi = R' = perp R
        # dX_i / d(theta, tx, ty, log s, omega) of each scan's own walk: (n, 5, 2)
        dX = np.zeros((self.n, 5, 2))
        dX[:, 0] = scale * perp(C)
        dX[:, 1, 0] = 1.0
        dX[:, 2, 1] = 1.0
        dX[:, 3] = scale * C
        dX[:, 4] = scale * perp(D)
        dX = dX[:, self.free]
        k = int(self.free.sum())
        m = self.pairs.shape[0]
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        G = closure_terms(X, self.pairs, self.sd, self.loss)[1]  # d r_c / d X_i = -d r_c / d X_j
        n_pri = len(self._priors(table))
        n_anc = self.anchor_index.shape[0]
        J = np.zeros((2 * m + 2 * n_anc + n_pri, self.W * k))
        gi = np.einsum("cab,ckb->cak", G, dX[i])  # (m, 2, k)
        gj = np.einsum("cab,ckb->cak", G, dX[j])
        for a in range(2):
            rows = 2 * np.arange(m) + a
            for col in range(k):
                np.add.at(J, (rows, w[i] * k + col), gi[:, a, col])
                np.add.at(J, (rows, w[j] * k + col), -gj[:, a, col])
        # anchors: d r_a / d z = dX_a / d z / ANCHOR_SD, in the columns of the anchor's walk
        if n_anc:
            a_i = self.anchor_index
            for c in range(2):
                rows = 2 * m + 2 * np.arange(n_anc) + c
                for col in range(k):
                    J[rows, w[a_i] * k + col] = dX[a_i, col, c] / ANCHOR_SD
        if self.centre:  # the centred log factor of walk v moves with every raw one: -1/W each
            ls_col = int(np.flatnonzero(np.flatnonzero(self.free) == 3)[0])
            present = np.flatnonzero(self.walks_present)
            own = np.zeros((J.shape[0],))
            own[:2 * m] = (gi[:, :, ls_col] - gj[:, :, ls_col]).reshape(-1)
            if n_anc:
                anc = dX[self.anchor_index, ls_col, :] / ANCHOR_SD
                own[2 * m:2 * m + 2 * n_anc] = anc.reshape(-1)
            J[:, present * k + ls_col] -= own[:, None] / present.size
        # priors: one block of W rows per free parameter, in _PARAMS order; then the gauge
        sds = [HEADING_OFFSET_SD, START_SD, START_SD, STEP_SCALE_SD, HEADING_DRIFT_SD]
        row = 2 * m + 2 * n_anc
        walks = np.arange(self.W)
        for col, p in enumerate(np.flatnonzero(self.free)):
            J[row + walks, walks * k + col] += 1.0 / sds[p]
            if p == 0:  # relative to the anchor's rotation
                J[row + walks, self.anchor * k] -= 1.0 / sds[p]
            row += self.W
        for r_, g_ in enumerate(np.flatnonzero(self.gauge)):  # theta, tx, ty: columns 0-2
            J[row + r_, self.anchor * k + g_] = 1.0 / GAUGE_SD
        return J


@dataclasses.dataclass(frozen=True)
class WalkGraphSolution:
    """What :func:`solve_walk_graph` found."""

    positions: np.ndarray  # (n, 2) the scans' positions
    table: np.ndarray  # (W, 5) each walk's pose: theta, tx, ty, log scale (raw), drift
    graph: "_Graph"  # the first stage's graph (its closure distances, anchors)
    history: list  # the negative cost: at the start, after each stage
    n_evaluations: int
    converged: bool
    message: str


def reference_walk(segment) -> int:
    """The walk with the most scans: the pose graph's reference (its gauge prior)."""
    walks, counts = np.unique(np.asarray(segment), return_counts=True)
    return int(walks[np.argmax(counts)])


def start_table(X, angles: dict, segment) -> np.ndarray:
    """(W, 5) walk poses from a placed map ``X`` (n, 2) of rigid PDR tracks and each walk's
    rotation ``angles`` ({walk: rad}): ``theta`` and the walk's first scan as its translation
    (a PDR track is 0 at its first scan), step factor and drift 0."""
    seg = np.asarray(segment)
    start = np.zeros((int(seg.max()) + 1, 5))
    for w in np.unique(seg):
        start[w, 0] = angles[int(w)]
        start[w, 1:3] = X[np.flatnonzero(seg == w)[0]]
    return start


def refine_placement(odo: Odometry, X, angles: dict):
    """The pose graph of ``odo``'s walks and WiFi closures (``odo.closures``;
    :func:`solve_walk_graph` with its defaults: rigid walks with a step factor and a heading drift, then every scan its
    own pose), started at a placed map ``X`` (n, 2) with its rotations ``angles``: ``(X, angles,
    phrase)``. The DGLVM's default placement (``odometry_placement="pose_graph"``,
    :func:`.placement.place_walks_for_fit`'s ``refine_joined``). Anchors are left out here (the
    caller moves the start onto them afterwards, as it does the vote's).

    Measured on the 7 IPIN 2023 routes (4 walks each, one component; ``benchmarks/
    odometry_maps.py --datasets IPIN``): the DGLVM's map from the vote alone 2.39 / 4.57 m on
    routes 02 / 03, from this start 1.10 / 1.74 m (the median over the routes 1.17 m both), the
    objective at the end higher on 6 of the 7 routes."""
    free = dataclasses.replace(odo, anchor_index=None, anchor_xy=None)
    sol = solve_walk_graph(free, odo.closures, reference_walk(odo.segment),
                           start_table(X, angles, odo.segment))
    return (sol.positions, {w: float(sol.table[w, 0]) for w in angles},
            f"the pose graph of its {len(odo.closures):,} closures "
            f"({sol.n_evaluations} evaluations)")


def solve_walk_graph(odo: Odometry, pairs, anchor: int, start, *, closure_sd: float = CLOSURE_SD,
                     step_scale: bool = True, heading_drift: bool = True, loss: str = "cauchy",
                     odometry_noise: float | None = ODOMETRY_NOISE,
                     max_iter: int = 100) -> WalkGraphSolution:
    """The pose graph (module docstring) of the walks of ``odo`` joined by the closures
    ``pairs`` (m, 2), started at the walk poses ``start`` (W, 5) (``theta, tx, ty`` of each
    walk's first scan; 0, 0 for its step factor and drift), with ``anchor`` the reference walk:
    the walks' poses by robust least squares, then (``odometry_noise`` not None) every scan its
    own pose (:func:`.pose_graph.relax_walks`)."""
    from scipy.optimize import least_squares

    graph = _Graph(odo, pairs, anchor, start, float(closure_sd), step_scale, heading_drift, loss)
    z0 = graph.pack(start)
    cost0 = 0.5 * float(np.sum(graph.residuals(z0) ** 2))
    res = least_squares(graph.residuals, z0, jac=graph.jacobian, method="trf",
                        max_nfev=int(max_iter), x_scale="jac", ftol=FTOL, xtol=FTOL, gtol=FTOL)
    table = graph.unpack(res.x)
    X = graph.positions(table)
    n_eval, converged, message = int(res.nfev), bool(res.status > 0), str(res.message)
    history = [-cost0, -float(res.cost)]
    if odometry_noise is not None:  # the second stage: every scan its own pose
        X, res2 = relax_walks(X, graph.seg, odo.variances, pairs, noise=float(odometry_noise),
                              closure_sd=float(closure_sd), loss=loss, reference=anchor,
                              anchor_index=graph.anchor_index, anchor_xy=graph.anchor_xy,
                              max_iter=int(max_iter), tol=FTOL)
        history.append(-float(res2.cost))
        n_eval += int(res2.nfev)
        converged = converged and bool(res2.status > 0)
        message = f"{message}; flexible walks: {res2.message}"
    return WalkGraphSolution(X, table, graph, history, n_eval, converged, message)


def _rigid_fit(P, X):
    """(theta, t) of the rotation + translation that best maps points P (k, 2) onto X (k, 2)
    about P's first point: ``X ~ R(theta) (P - P0) + t``."""
    theta, _, t = _weighted_fit(P - P[0], X, np.ones(len(P)))  # equal weights, no scale
    return theta, t


# ----------------------------------------------------------------------------- new walks


@dataclasses.dataclass
class _WithTrace(PreparedData):
    """Prepared data with the trace they came from (for the new walks' PDR)."""

    trace: ScanTrace | None = None


def pdr_at_scans(trace: ScanTrace) -> np.ndarray:
    """(n, 2) each walk's PDR track (:func:`wifislam.data.pdr.pdr`) at its scans, NaN for the
    scans of a walk without inertial streams, or whose streams give no track."""
    from ..data.pdr import pdr, positions_at

    out = np.full((trace.n_scans, 2), np.nan)
    for w, streams in enumerate(tuple(getattr(trace, "inertial", ()) or ())):
        rows = np.flatnonzero(trace.segment == w)
        if streams is None or rows.size == 0:
            continue
        try:
            track = pdr(streams)
        except WifiSlamError:
            continue  # (too short, a stream missing): this walk is placed by WiFi alone
        out[rows] = positions_at(track, trace.times[rows])
    return out


def _weighted_fit(P, X, u, theta=None, scale=1.0, scale_sd=None):
    """(theta, s, t): the rotation, scale and translation minimising
    ``sum u_i |s R P_i + t - X_i|^2 + ((s - scale) / (scale scale_sd))^2`` in closed form
    (``theta`` given: not fitted; ``scale_sd`` None: ``s = scale``). The best rotation does not
    depend on the scale (the cross-covariance's angle), so each step is exact."""
    mp, mx = (u @ P) / u.sum(), (u @ X) / u.sum()
    A, B = P - mp, X - mx
    if theta is None:
        theta = math.atan2(float(np.sum(u * (A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]))),
                           float(np.sum(u[:, None] * A * B)))
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    scale = float(scale)
    if scale_sd is not None:
        prec = 1.0 / (scale * float(scale_sd)) ** 2
        cross = float(np.sum(u[:, None] * (A @ R.T) * B))
        scale = max((cross + prec * scale) / (float(np.sum(u[:, None] * A**2)) + prec), 1e-3)
    return theta, scale, mx - scale * R @ mp


def place_track(P, X, var, use=None, *, sd: float = 2.0, loss: str = "cauchy",
                scale: float = 1.0, scale_sd: float | None = STEP_SCALE_SD,
                theta0: float | None = None, max_iter: int = 50):
    """A new walk's PDR track placed on the map: the rotation, translation and step factor of
    ``P`` onto its scans' WiFi placements ``X``, robust and weighted.

    P : (k, 2) the walk's PDR track at its scans; X : (k, 2) the WiFi placements, ``var`` (k, 2)
    their variances; ``use`` (k,) bool: the placements fitted to (default all).

    Minimises ``sum_i rho(|s R(theta) P_i + t - X_i|^2 / sigma_i^2)`` over ``(theta, s, t)``
    plus ``((s - scale) / (scale scale_sd))^2`` (the step factor's prior, as the training walks'
    :data:`~.odometry.STEP_SCALE_SD`, about ``scale``; ``scale_sd=None`` keeps ``s = scale``),
    with ``sigma_i^2 = mean(var_i) + sd^2`` (a WiFi placement is trusted to ``sd`` metres however
    tight its neighbours are) and ``rho`` the robust ``loss`` (:func:`robust_loss`), by
    iteratively reweighted least squares (weights ``rho'(q_i) / sigma_i^2``, each step in closed
    form: :func:`_weighted_fit`). Two starts: the plain weighted fit, and the rotation ``theta0``
    (the training walks' mean heading offset: PDR headings share the magnetic frame) with its
    best scale and translation; the lower cost wins. As the odometry edges of Huang et al. 2011
    keep a walk's shape, the track is moved and scaled but not bent.

    Returns ``(positions (k, 2), variance (k, 2))``: the variance per coordinate is the
    robustly weighted mean squared residual, half of ``sum w_i |r_i|^2 / sum w_i`` (with
    ``w_i = rho'(q_i)``), times ``1 + 1 / k_eff`` for the transform's own uncertainty
    (``k_eff``: the effective number of placements), plus :data:`VAR_FLOOR`.
    """
    P = np.asarray(P, float)
    X = np.asarray(X, float)
    k = P.shape[0]
    use = np.ones(k, bool) if use is None else np.asarray(use, bool)
    if P.shape != (k, 2) or X.shape != (k, 2) or not (np.isfinite(P).all()
                                                        and np.isfinite(X[use]).all()):
        raise WifiSlamError(f"place_track: expected finite (k, 2) track and placements, got "
                            f"{P.shape} and {X.shape}")
    if use.sum() < 2:
        raise WifiSlamError("place_track needs at least 2 WiFi placements")
    if not float(scale) > 0:
        raise WifiSlamError(f"place_track: scale must be positive, got {scale}")
    Pu, Xu = P[use], X[use]
    sig2 = np.mean(np.asarray(var, float)[use], axis=1) + float(sd) ** 2

    def cost(theta, s, t):
        R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        q = np.sum((s * Pu @ R.T + t - Xu) ** 2, axis=1) / sig2
        rho, drho = robust_loss(q, loss)
        prior = 0.0 if scale_sd is None else ((s - scale) / (scale * scale_sd)) ** 2
        return float(np.sum(rho)) + prior, drho

    def solve(theta_fixed):
        fit = _weighted_fit(Pu, Xu, 1.0 / sig2, theta_fixed, scale, scale_sd)
        for _ in range(int(max_iter)):
            w = cost(*fit)[1]
            new = _weighted_fit(Pu, Xu, w / sig2, None, scale, scale_sd)
            done = (abs(new[0] - fit[0]) < 1e-10 and abs(new[1] - fit[1]) < 1e-10
                    and np.abs(new[2] - fit[2]).max() < 1e-9)
            fit = new
            if done:
                break
        return cost(*fit)[0], fit

    fits = [solve(None)] + ([solve(float(theta0))] if theta0 is not None else [])
    theta, s, t = min(fits, key=lambda f: f[0])[1]
    R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    placed = s * P @ R.T + t
    r2 = np.sum((placed[use] - Xu) ** 2, axis=1)
    w = robust_loss(r2 / sig2, loss)[1]
    k_eff = float(w.sum() ** 2 / np.sum(w**2))
    v = 0.5 * float(np.sum(w * r2) / w.sum()) * (1.0 + 1.0 / k_eff) + VAR_FLOOR
    return placed, np.full((k, 2), v)


#: the fewest WiFi-placed scans of a new walk for its PDR track to be fitted to them
MIN_TRACK_SCANS = 5


class GraphSLAM(LatentModel):
    """Pose-graph WiFi-SLAM baseline (Huang et al., "Efficient, generalized indoor WiFi
    GraphSLAM", ICRA 2011): every walk's PDR track, rigid up to a rotation and translation (and a
    step factor), joined to the others by WiFi loop closures, robust least squares.

    See the module docstring for the model, the closures and how new scans are placed. Needs the
    inertial streams of every walk (``trace.inertial``; a clear error otherwise).

    Parameters
    ----------
    closure_neighbors : a closure joins mutual ``closure_neighbors``-nearest neighbours (per pair
        of walks) in signal space
    min_common_aps : APs both scans of a closure must have heard
    closure_quantile : keep the candidate closures with a similarity at least this quantile of all
        candidates' (0 keeps every mutual neighbour pair)
    closure_sd : metres; a closure's distance is divided by it (and the robust loss acts at ~1)
    loss : ``scipy.optimize.least_squares`` loss: "cauchy" (default), "soft_l1", "huber",
        "arctan" or "linear"
    step_scale : fit a step-length factor per walk (prior at 1, sd 10 %)
    heading_drift : fit a heading drift per walk (rad/s; bends the walk slightly)
    within_walk_gap_s : also close loops within a walk between scans at least this many seconds
        apart (None: only between walks)
    closure_scope : "global" (mutual neighbours among all the scans a scan may close with) or
        "walk_pairs" (mutual neighbours per pair of walks; :func:`wifi_closures`)
    init : "path_loss" (default: the WiFi-similarity placement of the PDR tracks, then each walk
        moved rigidly by a path-loss model, :func:`.placement.place_walks_for_fit`),
        "place_walks" (the similarity placement alone) or an (n, 2) array of starting positions
        (each walk's track rigidly fitted to them)
    odometry_noise : after the rigid walk poses, let every scan move, tied to the previous scan
        of its walk with this many times the PDR's displacement variance (module docstring,
        "Flexible walks"); None: the walks stay rigid
    n_neighbors : training scans whose positions place a new scan (module docstring)
    localize_pdr : place a new walk with inertial streams by its own PDR track, rigidly fitted to
        its scans' WiFi placements (:func:`place_track`); False: WiFi alone, scan by scan
    max_iter : function evaluations of the least-squares solver (``max_nfev``), per stage
    preprocessing : how the scans are stored (:class:`~wifislam.data.Preprocessing`); the
        similarities use the heard readings in dBm whatever it is
    min_ap_scans : drop APs heard in fewer training scans

    Fitted attributes: ``latent_mean_`` (n, 2) map in metres, ``latent_var_``, ``heading_offset_``
    (rad), ``translation_`` (W, 2), ``step_scale_``, ``heading_drift_`` (rad/s) per walk,
    ``closures_`` (m, 2) scan pairs, ``closure_similarity_``, ``closure_distance_`` (m, metres in
    the fitted map), ``closure_accepted_``, ``walk_component_`` (W,), ``joined_`` (W,) bool,
    ``anchor_walk_`` (the reference walk of the gauge), ``pdr_positions_`` (each walk's PDR
    track at its scans), ``odometry_`` (the :class:`~.odometry.Odometry` of the training scans,
    with the anchors' scans and positions when the fit had anchors).

    ``fit(trace, anchors=...)`` takes :class:`~wifislam.data.anchors.Anchors`: the map then comes
    out in the anchors' (building) frame (module docstring).
    """

    method = "graphslam"
    supports_anchors = True

    @property
    def map_in_metres(self) -> bool:
        """True: the map is the walks' PDR, in metres."""
        return True

    def __init__(self, closure_neighbors: int = 2, min_common_aps: int = 3,
                 closure_quantile: float = 0.0, closure_sd: float = CLOSURE_SD, loss: str = "cauchy",
                 step_scale: bool = True, heading_drift: bool = True,
                 within_walk_gap_s: float | None = None, closure_scope: str = "global",
                 init="path_loss", odometry_noise: float | None = ODOMETRY_NOISE,
                 n_neighbors: int = 3, localize_pdr: bool = True, max_iter: int = 100,
                 preprocessing="uw-classic", min_ap_scans: int = 1):
        self.closure_neighbors = closure_neighbors
        self.min_common_aps = min_common_aps
        self.closure_quantile = closure_quantile
        self.closure_sd = closure_sd
        self.loss = loss
        self.step_scale = step_scale
        self.heading_drift = heading_drift
        self.within_walk_gap_s = within_walk_gap_s
        self.closure_scope = closure_scope
        self.init = init
        self.odometry_noise = odometry_noise
        self.n_neighbors = n_neighbors
        self.localize_pdr = localize_pdr
        self.max_iter = max_iter
        self.preprocessing = preprocessing
        self.min_ap_scans = min_ap_scans

    # ------------------------------------------------------------------ settings
    def _validate_params(self):
        super()._validate_params()
        for name in ("closure_neighbors", "n_neighbors", "max_iter"):
            if int(getattr(self, name)) < 1:
                raise WifiSlamError(f"{name} must be >= 1, got {getattr(self, name)}")
        if int(self.min_common_aps) < 0:
            raise WifiSlamError(f"min_common_aps must be >= 0, got {self.min_common_aps}")
        if not 0.0 <= float(self.closure_quantile) < 1.0:
            raise WifiSlamError(f"closure_quantile must be in [0, 1), got {self.closure_quantile}")
        if not float(self.closure_sd) > 0:
            raise WifiSlamError(f"closure_sd must be positive, got {self.closure_sd}")
        if self.loss not in LOSSES:
            raise WifiSlamError(f"unknown loss '{self.loss}'; choose one of {', '.join(LOSSES)}")
        if self.within_walk_gap_s is not None and not float(self.within_walk_gap_s) > 0:
            raise WifiSlamError(f"within_walk_gap_s must be positive or None, "
                                f"got {self.within_walk_gap_s}")
        if self.closure_scope not in ("global", "walk_pairs"):
            raise WifiSlamError(f"closure_scope must be 'global' or 'walk_pairs', "
                                f"got '{self.closure_scope}'")
        if self.odometry_noise is not None and not float(self.odometry_noise) > 0:
            raise WifiSlamError(f"odometry_noise must be positive or None, "
                                f"got {self.odometry_noise}")
        if isinstance(self.init, str) and self.init not in PLACEMENTS:
            raise WifiSlamError(f"init must be one of {', '.join(PLACEMENTS)} or an (n, 2) array,"
                                f" got '{self.init}'")

    # ------------------------------------------------------------------ data
    def _dbm(self, Y, heard):
        """Heard readings in dBm (NaN where not heard) of signals in the model's preprocessing."""
        rssi = np.asarray(self.preprocessing_.inverse_transform(np.asarray(Y, float)), float)
        return np.where(heard, rssi, np.nan)

    @staticmethod
    def _odometry(trace: ScanTrace) -> Odometry:
        from ..data.inertial import require_inertial

        require_inertial(trace, "graphslam needs PDR (the inertial streams: accelerometer, "
                                "gyroscope and orientation) of every walk",
                         "Load the phone files with their inertial lines, or use a WiFi-only "
                         "method (dglvm, isomap)")
        return Odometry.from_trace(trace)

    # ------------------------------------------------------------------ fitting
    def _fit(self, trace: ScanTrace, *, checkpoint, should_stop, resume, anchors=None):
        """Build and solve the pose graph of ``trace`` (its ground truth is ignored), with the
        known positions ``anchors`` (:class:`~wifislam.data.anchors.Anchors`) if given."""
        start_clock = time.perf_counter()
        with stage(f"dead reckoning (PDR) of {trace.n_segments} walk(s)"):
            odo = self._odometry(trace)
        if anchors is not None:
            if not callable(getattr(anchors, "match", None)):
                raise WifiSlamError(f"anchors must be an Anchors (wifislam.data.anchors), got "
                                    f"{type(anchors).__name__}")
            if len(anchors):
                odo = odo.with_anchors(*anchors.match(trace))
        prep = self._fit_preprocessing(trace)
        n = prep.Y.shape[0]
        seg = np.asarray(trace.segment)
        W = int(seg.max()) + 1
        rssi = self._dbm(prep.Y, prep.heard)
        self.train_heard_ = np.array(prep.heard)
        _, self.level_dbm_ = levelled_dbm(rssi, seg)
        P = odo.positions()
        self.pdr_positions_ = P
        walks = np.unique(seg)
        anchor = reference_walk(seg)
        start = np.zeros((W, 5))
        if isinstance(self.init, str):  # "path_loss" or "place_walks"
            t0 = time.perf_counter()
            with stage("placing the walks (similarity vote, then radio model)"):
                X0, angles, how = place_walks_for_fit(rssi, P, seg, self.init, anchor=anchor)
            self.placement_ = f"{W} walks placed {how} in {time.perf_counter() - t0:.1f} s"
            start = start_table(X0, angles, seg)
        else:
            X0 = np.asarray(self.init, float)
            if X0.shape != (n, 2) or not np.isfinite(X0).all():
                raise WifiSlamError(f"init: expected a finite ({n}, 2) array of starting "
                                    f"positions, got shape {X0.shape}")
            for w in walks:
                rows = np.flatnonzero(seg == w)
                theta, t = _rigid_fit(P[rows], X0[rows])
                start[w, 0], start[w, 1:3] = theta, t
        if odo.n_anchors:  # the starting map moved rigidly onto the anchors (Umeyama 1991)
            placed = _Graph(odo, np.zeros((0, 2), np.int64), anchor, start, 1.0, False, False)
            X_al, start[:, 0] = align_to_anchors(placed.positions(start), start[:, 0], odo)
            for w in walks:
                start[w, 1:3] = X_al[np.flatnonzero(seg == w)[0]]
        with stage("WiFi loop closures"):
            pairs, sim = wifi_closures(rssi, seg, trace.times,
                                       neighbors=int(self.closure_neighbors),
                                       min_common_aps=int(self.min_common_aps),
                                       quantile=float(self.closure_quantile),
                                       within_walk_gap_s=self.within_walk_gap_s,
                                       scope=self.closure_scope)
        with stage(f"solving the pose graph ({len(pairs)} closures)"):
            sol = solve_walk_graph(odo, pairs, anchor, start, closure_sd=float(self.closure_sd),
                                   step_scale=self.step_scale, heading_drift=self.heading_drift,
                                   loss=self.loss, odometry_noise=self.odometry_noise,
                                   max_iter=int(self.max_iter))
        graph, table, X, history = sol.graph, sol.table, sol.positions, sol.history
        n_eval, converged, message = sol.n_evaluations, sol.converged, sol.message
        dist = graph.closure_distances(X)
        accepted = dist <= ACCEPT_SDS * float(self.closure_sd)
        comp = walk_components(pairs, accepted, seg)
        self.heading_offset_ = table[:, 0].copy()
        self.translation_ = table[:, 1:3].copy()
        self.step_scale_ = np.exp(graph.log_scales(table))
        self.heading_drift_ = table[:, 4].copy()
        self.anchor_walk_ = anchor
        self.odometry_ = odo
        self.closures_ = pairs
        self.closure_similarity_ = np.asarray(sim, float)
        self.closure_distance_ = dist
        self.closure_accepted_ = accepted
        self.walk_component_ = comp
        self.joined_ = comp == 0
        self.latent_mean_ = X
        self.latent_var_ = np.full_like(X, float(self.closure_sd) ** 2)
        self.relevance_ = np.ones(2)
        self.objective_ = history[-1]  # the last stage's negative cost
        self.fit_result_ = FitResult(
            params={}, objective_history=history, n_iter=n_eval,
            wall_time=time.perf_counter() - start_clock, converged=converged, message=message)

    # ------------------------------------------------------------------ new scans
    def metric_weights(self) -> np.ndarray:
        """Ones: the map is in metres."""
        self._check_fitted()
        return np.ones(2)

    def _prepare(self, trace: ScanTrace, warn: bool = False) -> PreparedData:
        """As :meth:`.base.LatentModel._prepare`, keeping the trace (its inertial streams) for
        :meth:`_infer`."""
        data = super()._prepare(trace, warn)
        if not getattr(trace, "inertial", ()):
            return data
        return _WithTrace(**vars(data), trace=trace)

    def _infer(self, data: PreparedData) -> tuple[np.ndarray, np.ndarray]:
        """Each scan placed by WiFi (:meth:`_wifi_placement`); then, with ``localize_pdr``, each
        walk of the new trace with inertial streams and at least :data:`MIN_TRACK_SCANS` placed
        scans replaced by its PDR track rigidly fitted to those placements (:func:`place_track`;
        module docstring)."""
        mean, var = self._wifi_placement(data)
        trace = getattr(data, "trace", None)
        if trace is None or not self.localize_pdr or mean.shape[0] == 0:
            return mean, var
        P = pdr_at_scans(trace)
        seg = np.asarray(data.segment).reshape(-1)
        placed = ~np.asarray(data.no_overlap, bool)
        theta0 = math.atan2(float(np.mean(np.sin(self.heading_offset_))),
                            float(np.mean(np.cos(self.heading_offset_))))
        scale = float(np.median(self.step_scale_))
        for w in np.unique(seg):
            rows = np.flatnonzero(seg == w)
            use = placed[rows] & np.isfinite(P[rows]).all(axis=1)
            if not np.isfinite(P[rows]).all() or use.sum() < MIN_TRACK_SCANS:
                continue  # no track, or too few WiFi placements to fit it to: WiFi alone
            X, v = place_track(P[rows], mean[rows], var[rows], use, sd=float(self.closure_sd),
                               loss=self.loss, scale=scale, theta0=theta0)
            mean[rows], var[rows] = X, v
        return mean, var

    def _wifi_placement(self, data: PreparedData) -> tuple[np.ndarray, np.ndarray]:
        """Similarity-weighted mean (and spread) of the map positions of the ``n_neighbors``
        most similar training scans (module docstring)."""
        k = data.Y.shape[0]
        if k == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        train, _ = levelled_dbm(self._dbm(self.train_signals_, self.train_heard_),
                                self.train_segment_, self.level_dbm_)
        new, _ = levelled_dbm(self._dbm(data.Y, data.heard), data.segment, self.level_dbm_)
        S = signal_similarity(new, train)
        kk = min(int(self.n_neighbors), S.shape[1])
        top = np.argsort(-S, axis=1, kind="stable")[:, :kk]
        w = np.take_along_axis(S, top, axis=1)
        w = np.where(w.sum(1, keepdims=True) > 0, w, 1.0)
        w = w / w.sum(1, keepdims=True)
        pts = self.latent_mean_[top]  # (k, kk, 2)
        mean = np.einsum("ik,ikd->id", w, pts)
        var = np.einsum("ik,ikd->id", w, (pts - mean[:, None, :]) ** 2) + VAR_FLOOR
        return mean, var

    # ------------------------------------------------------------------ persistence
    def _save_state(self):
        arrays, meta = super()._save_state()
        arrays.update(train_heard=self.train_heard_, pdr_positions=self.pdr_positions_,
                      heading_offset=self.heading_offset_, translation=self.translation_,
                      step_scale=self.step_scale_, heading_drift=self.heading_drift_,
                      closures=self.closures_, closure_similarity=self.closure_similarity_,
                      closure_distance=self.closure_distance_,
                      closure_accepted=self.closure_accepted_,
                      walk_component=self.walk_component_)
        odo = self.odometry_
        if odo is not None:
            none = not odo.n_anchors
            arrays.update({"odometry/displacements": odo.displacements,
                           "odometry/variances": odo.variances, "odometry/times": odo.times,
                           "odometry/segment": odo.segment,
                           "odometry/anchor_index": (np.zeros(0, np.int64) if none
                                                     else odo.anchor_index),
                           "odometry/anchor_xy": np.zeros((0, 2)) if none else odo.anchor_xy})
        meta["model"] = {"level_dbm": float(self.level_dbm_), "anchor_walk": int(self.anchor_walk_),
                         "objective": float(self.objective_)}
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays, meta):
        model = super()._load_state(arrays, meta)
        model.train_heard_ = np.asarray(arrays["train_heard"], bool)
        model.pdr_positions_ = np.asarray(arrays["pdr_positions"], float)
        for name in ("heading_offset", "translation", "step_scale", "heading_drift",
                     "closure_similarity", "closure_distance"):
            setattr(model, name + "_", np.asarray(arrays[name], float))
        model.closures_ = np.asarray(arrays["closures"], np.int64).reshape(-1, 2)
        model.closure_accepted_ = np.asarray(arrays["closure_accepted"], bool)
        model.walk_component_ = np.asarray(arrays["walk_component"], np.int64)
        model.joined_ = model.walk_component_ == 0
        model.level_dbm_ = float(meta["model"]["level_dbm"])
        model.anchor_walk_ = int(meta["model"]["anchor_walk"])
        model.objective_ = float(meta["model"]["objective"])
        model.odometry_ = None  # (saved before anchors: no odometry in the file)
        if "odometry/displacements" in arrays:
            model.odometry_ = Odometry(arrays["odometry/displacements"],
                                       arrays["odometry/variances"], arrays["odometry/times"],
                                       arrays["odometry/segment"])
            if np.asarray(arrays["odometry/anchor_index"]).size:
                model.odometry_ = model.odometry_.with_anchors(arrays["odometry/anchor_index"],
                                                               arrays["odometry/anchor_xy"])
        if model.train_heard_.shape != model.train_signals_.shape:
            raise ValueError("heard mask and training signals differ in shape")
        return model
