"""The one data model of wifislam: a trace of WiFi scans.

A :class:`ScanTrace` holds ``n`` scans over ``p`` access points (APs):

* ``rssi`` (n, p) float64, dBm, ``NaN`` where the AP was not heard in that scan;
* ``times`` (n,) seconds, increasing within each segment;
* ``ap_ids`` (p,) AP identifiers (MAC/BSSID strings);
* ``positions`` (n, 2) metres, optional ground truth, with ``interpolated`` (n,) flags for
  positions interpolated in time between surveyed waypoints;
* ``segment`` (n,) int: which recorded walk each scan belongs to. A single walk has all zeros;
  :func:`concatenate` gives each input its own segment, so that the dynamics prior treats them as
  independent chains. ``segment_names`` names them.
* ``splits``: named index sets, e.g. the classic ``train``/``test`` split of the UW data.

Traces are immutable in spirit: every helper returns a new trace.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Mapping, Sequence

import numpy as np

from ..errors import TraceValidationError

__all__ = ["ScanTrace", "concatenate", "MIN_SCANS"]

#: A trace must hold at least this many scans to be of any use to a latent-variable model.
MIN_SCANS = 3


@dataclasses.dataclass(frozen=True, eq=False)
class ScanTrace:
    """WiFi scans of one or more walks, validated on construction.

    Parameters
    ----------
    rssi : (n, p) array
        Received signal strength in dBm; ``NaN`` = AP not heard. Values must be negative.
    times : (n,) array
        Scan times in seconds, strictly increasing within each segment.
    ap_ids : sequence of str, length p
        Unique AP identifiers.
    positions : (n, 2) array, optional
        Ground-truth positions in metres (``NaN`` rows allowed where unknown).
    interpolated : (n,) bool array, optional
        True where a position was interpolated between waypoints rather than measured.
    name, source, format : str
        A display name, where the data came from (usually a path) and the file format.
    segment : (n,) int array, optional
        Walk index of each scan (default: one walk).
    segment_names : sequence of str, optional
        One name per segment.
    splits : mapping of str to index arrays, optional
        Named subsets, e.g. ``{"train": ..., "test": ...}``.
    """

    rssi: np.ndarray
    times: np.ndarray
    ap_ids: tuple
    positions: np.ndarray | None = None
    interpolated: np.ndarray | None = None
    name: str = "trace"
    source: str = ""
    format: str = ""
    segment: np.ndarray | None = None
    segment_names: tuple = ()
    splits: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        where = f"trace '{self.name}'" + (f" ({self.source})" if self.source else "")
        try:
            rssi = np.array(self.rssi, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TraceValidationError(f"{where}: rssi is not numeric ({exc})") from None
        if rssi.ndim != 2:
            raise TraceValidationError(f"{where}: rssi must be 2-D (scans x APs), got shape {rssi.shape}")
        n, p = rssi.shape
        if n < MIN_SCANS:
            raise TraceValidationError(f"{where}: {n} scans; at least {MIN_SCANS} are needed")
        if p == 0:
            raise TraceValidationError(f"{where}: no access point")
        if np.isinf(rssi).any():
            raise TraceValidationError(f"{where}: rssi contains infinite values")
        if (rssi[~np.isnan(rssi)] >= 0).any():
            i, j = np.argwhere(rssi >= 0)[0]
            raise TraceValidationError(
                f"{where}: RSSI must be negative dBm, scan {i} AP {j} has {rssi[i, j]:g}"
            )
        ap_ids = tuple(str(a) for a in self.ap_ids)
        if len(ap_ids) != p:
            raise TraceValidationError(f"{where}: {len(ap_ids)} AP ids for {p} rssi columns")
        if len(set(ap_ids)) != p:
            dup = sorted({a for a in ap_ids if ap_ids.count(a) > 1})
            raise TraceValidationError(f"{where}: duplicate AP ids {dup[:5]}")
        times = np.array(self.times, dtype=np.float64).reshape(-1)
        if times.shape != (n,):
            raise TraceValidationError(f"{where}: {times.shape[0]} times for {n} scans")
        if not np.isfinite(times).all():
            raise TraceValidationError(f"{where}: scan times must be finite")
        segment = (
            np.zeros(n, dtype=np.int64)
            if self.segment is None
            else np.asarray(self.segment, dtype=np.int64).reshape(-1)
        )
        if segment.shape != (n,):
            raise TraceValidationError(f"{where}: segment must have one entry per scan")
        for s in np.unique(segment):
            t = times[segment == s]
            if (np.diff(t) <= 0).any():
                raise TraceValidationError(
                    f"{where}: scan times must be strictly increasing within a walk (segment {s})"
                )
        n_seg = int(segment.max()) + 1 if n else 0
        names = tuple(str(s) for s in self.segment_names) or (
            (self.name,) if n_seg == 1 else tuple(f"{self.name}[{k}]" for k in range(n_seg))
        )
        if len(names) < n_seg:
            raise TraceValidationError(f"{where}: {len(names)} segment names for {n_seg} segments")
        positions = interpolated = None
        if self.positions is not None:
            positions = np.array(self.positions, dtype=np.float64)
            if positions.shape != (n, 2):
                raise TraceValidationError(f"{where}: positions must be (n, 2), got {positions.shape}")
            interpolated = (
                np.zeros(n, dtype=bool)
                if self.interpolated is None
                else np.asarray(self.interpolated, dtype=bool).reshape(-1)
            )
            if interpolated.shape != (n,):
                raise TraceValidationError(f"{where}: interpolated must have one flag per scan")
        splits = {}
        for key, idx in dict(self.splits).items():
            idx = np.asarray(idx, dtype=np.int64).reshape(-1)
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise TraceValidationError(f"{where}: split '{key}' indexes outside 0..{n - 1}")
            splits[str(key)] = idx
        for arr in (rssi, times, segment) + ((positions, interpolated) if positions is not None else ()):
            arr.setflags(write=False)
        set_("rssi", rssi)
        set_("times", times)
        set_("ap_ids", ap_ids)
        set_("positions", positions)
        set_("interpolated", interpolated)
        set_("segment", segment)
        set_("segment_names", names)
        set_("splits", splits)

    # ------------------------------------------------------------------ basic facts
    @property
    def n_scans(self) -> int:
        return self.rssi.shape[0]

    @property
    def n_aps(self) -> int:
        return self.rssi.shape[1]

    @property
    def heard(self) -> np.ndarray:
        """(n, p) bool: True where the AP was heard."""
        return ~np.isnan(self.rssi)

    @property
    def has_ground_truth(self) -> bool:
        return self.positions is not None and bool(np.isfinite(self.positions).all(axis=1).any())

    @property
    def n_segments(self) -> int:
        return int(self.segment.max()) + 1

    @property
    def duration(self) -> float:
        """Sum of the durations of the walks, in seconds."""
        return float(sum(np.ptp(self.times[self.segment == s]) for s in np.unique(self.segment)))

    @property
    def scan_interval(self) -> float:
        """Median time between consecutive scans of one walk, in seconds."""
        gaps = [np.diff(self.times[self.segment == s]) for s in np.unique(self.segment)]
        gaps = np.concatenate(gaps) if gaps else np.array([])
        return float(np.median(gaps)) if gaps.size else float("nan")

    def __len__(self) -> int:
        return self.n_scans

    def __repr__(self) -> str:
        gt = "with ground truth" if self.has_ground_truth else "no ground truth"
        return f"ScanTrace(name={self.name!r}, scans={self.n_scans}, aps={self.n_aps}, {gt})"

    def summary(self) -> dict:
        """A dictionary of the facts that ``wifislam info`` prints."""
        heard = self.heard
        vals = self.rssi[heard]
        return {
            "name": self.name,
            "source": self.source,
            "format": self.format,
            "scans": self.n_scans,
            "aps": self.n_aps,
            "segments": self.n_segments,
            "duration_s": self.duration,
            "scan_interval_s": self.scan_interval,
            "mean_aps_per_scan": float(heard.sum(axis=1).mean()),
            "rssi_min_dbm": float(vals.min()) if vals.size else float("nan"),
            "rssi_max_dbm": float(vals.max()) if vals.size else float("nan"),
            "ground_truth": self.has_ground_truth,
            "interpolated_positions": bool(self.interpolated.any()) if self.interpolated is not None else False,
            "splits": {k: int(len(v)) for k, v in self.splits.items()},
        }

    # ------------------------------------------------------------------ selection
    def subset(self, index, name: str | None = None) -> "ScanTrace":
        """The scans at ``index`` (integer indices or a boolean mask), in the order given."""
        idx = np.arange(self.n_scans)[np.asarray(index)]
        seg_old = self.segment[idx]
        used = np.unique(seg_old)
        remap = {int(s): k for k, s in enumerate(used)}
        return dataclasses.replace(
            self,
            rssi=self.rssi[idx],
            times=self.times[idx],
            positions=None if self.positions is None else self.positions[idx],
            interpolated=None if self.interpolated is None else self.interpolated[idx],
            segment=np.array([remap[int(s)] for s in seg_old], dtype=np.int64),
            segment_names=tuple(self.segment_names[int(s)] for s in used),
            splits={},
            name=name or self.name,
        )

    def split(self, name: str) -> "ScanTrace":
        """The named split, e.g. ``trace.split("train")``."""
        if name not in self.splits:
            known = ", ".join(sorted(self.splits)) or "none"
            raise KeyError(f"trace '{self.name}' has no split '{name}' (known: {known})")
        return self.subset(self.splits[name], name=f"{self.name}:{name}")

    @property
    def train(self) -> "ScanTrace":
        """The ``train`` split (UW data: scans 1-215; .slam files: first half)."""
        return self.split("train")

    @property
    def test(self) -> "ScanTrace":
        """The ``test`` split (UW data: scans 216-394; .slam files: second half)."""
        return self.split("test")

    def split_at(self, index: int) -> tuple["ScanTrace", "ScanTrace"]:
        """Scans ``[:index]`` and ``[index:]``."""
        if not 0 < index < self.n_scans:
            raise ValueError(f"split index must be in 1..{self.n_scans - 1}, got {index}")
        return (self.subset(np.arange(index), name=f"{self.name}[:{index}]"),
                self.subset(np.arange(index, self.n_scans), name=f"{self.name}[{index}:]"))

    def split_time(self, t: float) -> tuple["ScanTrace", "ScanTrace"]:
        """Scans before time ``t`` and at or after it."""
        before = self.times < t
        return self.subset(before), self.subset(~before)

    def with_halves(self) -> "ScanTrace":
        """The same trace with ``train``/``test`` splits = first/second half of the scans."""
        h = self.n_scans // 2
        return dataclasses.replace(
            self, splits={"train": np.arange(h), "test": np.arange(h, self.n_scans)}
        )

    def select_aps(self, ap_ids: Sequence[str] | None = None, min_scans: int = 1) -> "ScanTrace":
        """Keep the APs in ``ap_ids`` (in that order; unknown ids give NaN columns) or, when
        ``ap_ids`` is None, the APs heard in at least ``min_scans`` scans."""
        if ap_ids is None:
            keep = np.flatnonzero(self.heard.sum(axis=0) >= min_scans)
            if keep.size == 0:
                raise TraceValidationError(
                    f"trace '{self.name}': no AP is heard in at least {min_scans} scans"
                )
            rssi = self.rssi[:, keep]
            ids = tuple(self.ap_ids[k] for k in keep)
        else:
            ids = tuple(str(a) for a in ap_ids)
            col = {a: k for k, a in enumerate(self.ap_ids)}
            rssi = np.full((self.n_scans, len(ids)), np.nan)
            for j, a in enumerate(ids):
                if a in col:
                    rssi[:, j] = self.rssi[:, col[a]]
        return dataclasses.replace(self, rssi=rssi, ap_ids=ids)


def concatenate(traces: Sequence[ScanTrace], name: str | None = None) -> ScanTrace:
    """Join traces into one, each input becoming its own segment (walk).

    The AP set is the union of the inputs' APs (in order of first appearance); readings of APs a
    trace never heard are NaN. Ground truth is kept only when every input has it.
    """
    traces = list(traces)
    if not traces:
        raise TraceValidationError("concatenate needs at least one trace")
    ids: dict[str, int] = {}
    for t in traces:
        for a in t.ap_ids:
            ids.setdefault(a, len(ids))
    ap_ids = tuple(ids)
    parts = [t.select_aps(ap_ids) for t in traces]
    with_gt = all(t.positions is not None for t in traces)
    if not with_gt and any(t.positions is not None for t in traces):
        warnings.warn("some traces lack ground truth; the concatenation keeps none", stacklevel=2)
    seg, names, off = [], [], 0
    for t in traces:
        seg.append(t.segment + off)
        names.extend(t.segment_names)
        off += t.n_segments
    return ScanTrace(
        rssi=np.vstack([t.rssi for t in parts]),
        times=np.concatenate([t.times for t in traces]),
        ap_ids=ap_ids,
        positions=np.vstack([t.positions for t in traces]) if with_gt else None,
        interpolated=np.concatenate([t.interpolated for t in traces]) if with_gt else None,
        name=name or "+".join(t.name for t in traces),
        source=";".join(t.source for t in traces if t.source),
        format=",".join(sorted({t.format for t in traces if t.format})),
        segment=np.concatenate(seg),
        segment_names=tuple(names),
    )
