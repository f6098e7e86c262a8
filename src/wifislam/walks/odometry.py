"""The walks' odometry: each scan's dead-reckoned displacement from the previous scan of its walk.

A phone's pedestrian dead reckoning (PDR, :mod:`.pdr`) gives, for consecutive scans ``i-1, i`` of
walk ``w``, the displacement ``d_i`` (metres, in the magnetic east-north frame) with a variance
``var_i`` that grows with the steps taken between them (:func:`.pdr.displacements_at`).
:class:`Odometry` holds them with the scans' times and walks, and optionally known positions
(anchors) and WiFi loop closures. The prior scales below are shared by every model of walks: the
latent odometry prior (:mod:`wifislam.models.odometry`), the pose graph (:mod:`.graph`,
:mod:`.pose_graph`) and the placement of new walks (:mod:`.tracks`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import WifiSlamError

__all__ = ["Odometry", "previous_scan", "HEADING_OFFSET_SD", "STEP_SCALE_SD", "HEADING_DRIFT_SD",
           "START_SD", "VARIANCE_FLOOR", "ANCHOR_SD"]

#: prior sd of a walk's heading offset theta_w, radians (29 degrees: the magnetic heading is a
#: median 6-12 degrees off the floor frame (reference notes), but on two IPIN 2023 routes the
#: walks of one phone model are 40-55 degrees off those of the other)
HEADING_OFFSET_SD = 0.5
#: prior sd of a walk's log step-length factor (10 %: Weinberg's K differs by ~10 % between the
#: ILC and IPIN walkers)
STEP_SCALE_SD = 0.1
#: prior sd of a walk's heading drift omega_w, rad/s (0.1 degree/s: with the fused heading a gyro
#: bias becomes a constant offset, not a drift; 15 degrees at the ends of a 5-minute walk)
HEADING_DRIFT_SD = math.radians(0.1)
#: prior sd of a walk's first position, metres (broad: the WiFi bound places the walks)
START_SD = 100.0
#: smallest displacement variance used, m^2
VARIANCE_FLOOR = 1e-4
#: sd of an anchor's known position, metres (a landmark's position as a user reads it off a plan)
ANCHOR_SD = 1.0


def previous_scan(segment) -> np.ndarray:
    """(n,) index of the previous scan of the same walk (in array order), -1 for a first scan."""
    seg = np.asarray(segment, dtype=np.int64).reshape(-1)
    prev = np.full(seg.shape[0], -1, dtype=np.int64)
    last: dict[int, int] = {}
    for i, s in enumerate(seg.tolist()):
        prev[i] = last.get(s, -1)
        last[s] = i
    return prev


@dataclasses.dataclass(frozen=True, eq=False)
class Odometry:
    """Each scan's displacement from the previous scan of its walk, with a variance.

    displacements : (n, 2) metres, x east, y north (the magnetic frame); 0 for a walk's first scan
    variances : (n,) m^2 per coordinate (ignored for a walk's first scan)
    times : (n,) scan times, seconds; segment : (n,) int walk of each scan
    tracks : the :class:`~wifislam.walks.pdr.PdrTrack` of each walk, when made by
        :meth:`from_trace` (else empty)
    anchor_index, anchor_xy : known positions (k, 2) of the scans ``anchor_index`` (k,)
        (:meth:`with_anchors`), or None
    closures : (m, 2) pairs of scans that WiFi says are at one place
        (:func:`.closures.wifi_closures`, :meth:`with_closures`), or None

    The previous scan of a walk is its previous scan in array order (as in
    :func:`~wifislam.walks.pdr.displacements_at`).
    """

    displacements: np.ndarray
    variances: np.ndarray
    times: np.ndarray
    segment: np.ndarray
    tracks: tuple = ()
    anchor_index: np.ndarray | None = None
    anchor_xy: np.ndarray | None = None
    closures: np.ndarray | None = None

    def __post_init__(self):
        d = np.array(self.displacements, dtype=np.float64)
        n = d.shape[0] if d.ndim == 2 else -1
        if d.ndim != 2 or d.shape[1] != 2:
            raise WifiSlamError(f"odometry displacements must be (n, 2), got {d.shape}")
        v = np.array(self.variances, dtype=np.float64).reshape(-1)
        t = np.array(self.times, dtype=np.float64).reshape(-1)
        seg = np.array(self.segment, dtype=np.int64).reshape(-1)
        if v.shape != (n,) or t.shape != (n,) or seg.shape != (n,):
            raise WifiSlamError(f"odometry: {n} displacements but {v.shape[0]} variances, "
                                f"{t.shape[0]} times and {seg.shape[0]} segment ids")
        prev = previous_scan(seg)
        step = prev >= 0
        if not (np.isfinite(d).all() and np.isfinite(t).all()):
            raise WifiSlamError("odometry displacements and times must be finite")
        if not (np.isfinite(v[step]).all() and (v[step] > 0).all()):
            bad = sorted({int(s) for s in seg[step & ~(np.isfinite(v) & (v > 0))]})
            raise WifiSlamError(f"odometry variances must be positive and finite (walks {bad[:5]}: "
                                "a walk without inertial streams has no odometry)")
        if (seg < 0).any():
            raise WifiSlamError("odometry segment ids must be non-negative")
        for name, a in (("displacements", d), ("variances", v), ("times", t), ("segment", seg)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "tracks", tuple(self.tracks))
        if (self.anchor_index is None) != (self.anchor_xy is None):
            raise WifiSlamError("anchors need both their scan indices and their positions")
        if self.anchor_index is not None:
            idx = np.array(self.anchor_index, dtype=np.int64).reshape(-1)
            xy = np.array(self.anchor_xy, dtype=np.float64).reshape(-1, 2)
            if idx.shape[0] != xy.shape[0] or not np.isfinite(xy).all():
                raise WifiSlamError(f"{idx.shape[0]} anchor scans but {xy.shape[0]} positions "
                                    "(finite x, y each)")
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise WifiSlamError(f"anchor scan indices must be in 0..{n - 1}")
            object.__setattr__(self, "anchor_index", idx)
            object.__setattr__(self, "anchor_xy", xy)
        if self.closures is not None:
            pairs = np.array(self.closures, dtype=np.int64).reshape(-1, 2)
            if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
                raise WifiSlamError(f"closure scan indices must be in 0..{n - 1}")
            object.__setattr__(self, "closures", pairs)

    def with_anchors(self, index, xy) -> "Odometry":
        """The same odometry with known positions ``xy`` (k, 2), metres in the building frame,
        of the scans ``index`` (k,) (:class:`~wifislam.data.anchors.Anchors`)."""
        return dataclasses.replace(self, anchor_index=index, anchor_xy=xy)

    def with_closures(self, pairs) -> "Odometry":
        """The same odometry with WiFi loop closures ``pairs`` (m, 2) of scan indices (the
        closure term of the objective, :class:`wifislam.models.gp.Closures`)."""
        return dataclasses.replace(self, closures=pairs)

    def to_arrays(self, prefix: str = "odometry/") -> dict:
        """The arrays a saved model keeps (``prefix`` + field name), read by
        :meth:`from_arrays`: displacements, variances, times, segment, and the anchors."""
        arrays = {"displacements": self.displacements, "variances": self.variances,
                  "times": self.times, "segment": self.segment}
        if self.n_anchors:
            arrays.update(anchor_index=self.anchor_index, anchor_xy=self.anchor_xy)
        return {prefix + k: np.asarray(v) for k, v in arrays.items()}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "odometry/") -> "Odometry | None":
        """The odometry :meth:`to_arrays` wrote into ``arrays`` (a mapping), or None where there
        is none (no PDR tracks: they are not saved)."""
        if prefix + "displacements" not in arrays:
            return None
        odo = cls(*(arrays[prefix + k] for k in ("displacements", "variances", "times",
                                                 "segment")))
        if prefix + "anchor_index" in arrays and np.asarray(arrays[prefix + "anchor_index"]).size:
            odo = odo.with_anchors(arrays[prefix + "anchor_index"], arrays[prefix + "anchor_xy"])
        return odo

    @property
    def n_anchors(self) -> int:
        return 0 if self.anchor_index is None else int(self.anchor_index.shape[0])

    @classmethod
    def from_trace(cls, trace, **pdr_options) -> "Odometry":
        """The PDR displacements of every walk of ``trace`` (``trace.inertial``), between its
        scans (:func:`~wifislam.walks.pdr.pdr_trace`, :func:`~wifislam.walks.pdr.displacements_at`;
        ``pdr_options`` go to :func:`~wifislam.walks.pdr.pdr`).

        Raises :class:`~wifislam.errors.WifiSlamError` naming the walks without inertial streams.
        """
        from ..data.inertial import require_inertial
        from .pdr import displacements_at, pdr_trace

        require_inertial(trace, "odometry needs the inertial streams of every walk",
                         "Load the files with their accelerometer, gyroscope and orientation "
                         "samples, or fit without odometry")
        tracks = pdr_trace(trace, **pdr_options)
        d, v = displacements_at(tracks, trace.times, trace.segment)
        return cls(d, v, trace.times, trace.segment, tuple(tracks))

    @property
    def n_scans(self) -> int:
        return self.displacements.shape[0]

    @property
    def n_walks(self) -> int:
        """Walk ids run 0 .. n_walks - 1 (a model has one set of walk parameters per id)."""
        return int(self.segment.max()) + 1 if self.n_scans else 0

    def positions(self) -> np.ndarray:
        """(n, 2) each walk's dead-reckoned track at its scans, from (0, 0) at its first scan."""
        prev = previous_scan(self.segment)
        out = np.zeros((self.n_scans, 2))
        for i in range(self.n_scans):
            if prev[i] >= 0:
                out[i] = out[prev[i]] + self.displacements[i]
        return out
