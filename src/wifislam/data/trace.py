"""The one data model of wifislam: a trace of WiFi scans.

A :class:`ScanTrace` holds ``n`` scans over ``p`` access points (APs):

* ``rssi`` (n, p) float64, dBm, ``NaN`` where the AP was not heard in that scan;
* ``times`` (n,) seconds, increasing within each segment;
* ``ap_ids`` (p,) AP identifiers (MAC/BSSID strings);
* ``positions`` (n, 2) metres, optional ground truth, with ``interpolated`` (n,) flags for
  positions interpolated in time between surveyed waypoints;
* ``floor`` (n,) float64, optional: the floor number of each scan where the file gives it
  (whole numbers, ``NaN`` where unknown, e.g. on the stairs between two floors); ``None`` when
  the file gives no floor at all. :attr:`ScanTrace.floors` lists the floors that occur.
* ``segment`` (n,) int: which recorded walk each scan belongs to. A single walk has all zeros;
  :func:`concatenate` gives each input its own segment, so that the dynamics prior treats them as
  independent chains. ``segment_names`` names them.
* ``splits``: named index sets, e.g. the classic ``train``/``test`` split of the UW data, with
  ``split_labels`` naming them for people (``"lap 1"``). Only a file whose data set defines a
  protocol split gets one (see :mod:`wifislam.data.formats`); any other trace has ``splits == {}``
  and :attr:`ScanTrace.train` raises :class:`MissingSplitError`.

Traces are immutable in spirit: every helper returns a new trace.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Mapping, Sequence

import numpy as np

from .inertial import InertialStreams
from ..errors import TraceValidationError, WifiSlamError

__all__ = ["ScanTrace", "concatenate", "MIN_SCANS", "MissingSplitError"]

#: A trace must hold at least this many scans to be of any use to a latent-variable model.
MIN_SCANS = 3


class MissingSplitError(WifiSlamError, KeyError):
    """A trace has no split of the requested name (e.g. ``trace.train`` on a file without one).

    A :class:`KeyError` too, so that code written as ``except KeyError`` keeps working.
    """

    def __str__(self) -> str:  # KeyError would show the message in quotes
        return str(self.args[0]) if self.args else ""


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
    split_labels : mapping of str to str, optional
        Names of (some of) the splits for messages, e.g. ``{"train": "lap 1"}``; see
        :meth:`describe_split`. Every key must be a split.
    inertial : sequence of InertialStreams or None, optional
        The inertial streams of each walk (one entry per segment; None for a walk without them),
        on the scans' clock; ``()`` when the trace has none (:mod:`wifislam.data.inertial`).
    floor : (n,) array, optional
        Floor number of each scan (whole numbers as the data set numbers its floors, e.g. 0 for
        the ground floor and -2 two below it; ``NaN`` or None entries where unknown). Stored as
        float64; None (default): no floor information.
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
    split_labels: Mapping[str, str] = dataclasses.field(default_factory=dict)
    inertial: tuple = ()
    floor: np.ndarray | None = None

    def __post_init__(self):
        where = f"trace '{self.name}'" + (f" ({self.source})" if self.source else "")
        rssi = _checked_rssi(self.rssi, where)
        n, p = rssi.shape
        ap_ids = _checked_ap_ids(self.ap_ids, p, where)
        times = _checked_times(self.times, n, where)
        segment = _checked_segment(self.segment, times, where)
        n_seg = int(segment.max()) + 1 if n else 0
        names = _checked_segment_names(self.segment_names, self.name, n_seg, where)
        positions, interpolated = _checked_truth(self.positions, self.interpolated, n, where)
        splits, labels = _checked_splits(self.splits, self.split_labels, n, where)
        inertial = _checked_inertial(self.inertial, n_seg, where)
        floor = _checked_floor(self.floor, n, where)
        truth = (positions, interpolated) if positions is not None else ()
        for arr in (rssi, times, segment) + truth + ((floor,) if floor is not None else ()):
            arr.setflags(write=False)
        checked = dict(rssi=rssi, times=times, ap_ids=ap_ids, positions=positions,
                       interpolated=interpolated, segment=segment, segment_names=names,
                       splits=splits, split_labels=labels, inertial=inertial, floor=floor)
        for key, value in checked.items():
            object.__setattr__(self, key, value)  # (a frozen dataclass)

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
    def floors(self) -> tuple[int, ...]:
        """The distinct known floor numbers of the scans, ascending; ``()`` without any."""
        if self.floor is None:
            return ()
        known = self.floor[~np.isnan(self.floor)]
        return tuple(int(f) for f in np.unique(known))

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
        out = {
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
        if self.floor is not None:
            out["floors"] = list(self.floors)
        if self.inertial:
            out["inertial"] = self.inertial_summary()
        return out

    @property
    def has_inertial(self) -> bool:
        """True when every walk carries inertial streams."""
        return bool(self.inertial) and all(s is not None for s in self.inertial)

    def inertial_summary(self) -> dict:
        """``{"walks": k, "streams": {name: median rate in Hz}}`` over the walks with inertial
        streams; ``{}`` without any."""
        walks = [s for s in self.inertial if s is not None]
        if not walks:
            return {}
        rates: dict[str, list] = {}
        for s in walks:
            for name, info in s.summary().items():
                rates.setdefault(name, []).append(info["rate_hz"])
        return {"walks": len(walks),
                "streams": {n: float(np.nanmedian(r)) for n, r in rates.items()}}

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
            floor=None if self.floor is None else self.floor[idx],
            segment=np.array([remap[int(s)] for s in seg_old], dtype=np.int64),
            segment_names=tuple(self.segment_names[int(s)] for s in used),
            splits={},
            split_labels={},
            inertial=tuple(self.inertial[int(s)] for s in used) if self.inertial else (),
            name=name or self.name,
        )

    def split(self, name: str) -> "ScanTrace":
        """The named split, e.g. ``trace.split("train")``, named e.g. "uw-floor, lap 1".

        Raises :class:`MissingSplitError` (a :class:`KeyError`) when the trace has no such split.
        """
        self._check_split(name)
        label = self.split_labels.get(name, f"split {name}")
        return self.subset(self.splits[name], name=f"{self.name}, {label}")

    def _check_split(self, name: str) -> None:
        if name not in self.splits:
            known = ", ".join(sorted(self.splits)) or "none"
            raise MissingSplitError(
                f"trace '{self.name}' has no split '{name}' (known: {known}); only files whose "
                "data set defines a protocol split (the UW paper file, the classic .slam files) "
                "get one: use the whole trace, or subset() it yourself"
            )

    def describe_split(self, name: str) -> str:
        """The split in words, for messages: ``"lap 1 of uw-floor: 215 of 394 scans"``.

        Uses the split's label when it has one (``split_labels``), else ``"split 'name'"``.
        """
        self._check_split(name)
        label = self.split_labels.get(name) or f"split '{name}'"
        return f"{label} of {self.name}: {len(self.splits[name])} of {self.n_scans} scans"

    @property
    def train(self) -> "ScanTrace":
        """The ``train`` split (UW paper file: lap 1; classic .slam files: first half)."""
        return self.split("train")

    @property
    def test(self) -> "ScanTrace":
        """The ``test`` split (UW paper file: lap 2; classic .slam files: second half)."""
        return self.split("test")

    def with_halves(self) -> "ScanTrace":
        """The same trace with ``train``/``test`` splits = first/second half of the scans."""
        h = self.n_scans // 2
        return dataclasses.replace(
            self, splits={"train": np.arange(h), "test": np.arange(h, self.n_scans)},
            split_labels={"train": "first half", "test": "second half"},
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
            if keep.size == self.n_aps:  # nothing dropped: no copy of the (n, p) readings
                return self
            rssi = self.rssi[:, keep]
            ids = tuple(self.ap_ids[k] for k in keep)
        else:
            ids = tuple(str(a) for a in ap_ids)
            if ids == tuple(self.ap_ids):  # the same columns in the same order: no copy
                return self
            col = {a: k for k, a in enumerate(self.ap_ids)}
            rssi = np.full((self.n_scans, len(ids)), np.nan)
            for j, a in enumerate(ids):
                if a in col:
                    rssi[:, j] = self.rssi[:, col[a]]
        return dataclasses.replace(self, rssi=rssi, ap_ids=ids)


# ---------------------------------------------------------------------- validation of the fields
# The checks of ScanTrace.__post_init__, in the order it runs them (the first failing one raises).
# ``where`` names the trace in every message: "trace 'NAME' (SOURCE)".


def _checked_rssi(values, where: str) -> np.ndarray:
    """``rssi`` as an (n, p) float64 array (a copy) of at least :data:`MIN_SCANS` scans and one AP,
    every reading a negative dBm or NaN (not heard)."""
    try:
        rssi = np.array(values, dtype=np.float64)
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
    return rssi


def _checked_ap_ids(ap_ids, p: int, where: str) -> tuple:
    """``ap_ids`` as a tuple of ``p`` distinct strings (one per rssi column)."""
    ap_ids = tuple(str(a) for a in ap_ids)
    if len(ap_ids) != p:
        raise TraceValidationError(f"{where}: {len(ap_ids)} AP ids for {p} rssi columns")
    if len(set(ap_ids)) != p:
        dup = sorted({a for a in ap_ids if ap_ids.count(a) > 1})
        raise TraceValidationError(f"{where}: duplicate AP ids {dup[:5]}")
    return ap_ids


def _checked_times(values, n: int, where: str) -> np.ndarray:
    """``times`` as (n,) finite float64 seconds (a copy, flattened)."""
    times = np.array(values, dtype=np.float64).reshape(-1)
    if times.shape != (n,):
        raise TraceValidationError(f"{where}: {times.shape[0]} times for {n} scans")
    if not np.isfinite(times).all():
        raise TraceValidationError(f"{where}: scan times must be finite")
    return times


def _checked_segment(values, times: np.ndarray, where: str) -> np.ndarray:
    """``segment`` as (n,) int64 walk indices (None: all zeros), the ``times`` (n,) strictly
    increasing within each walk."""
    n = times.shape[0]
    segment = (
        np.zeros(n, dtype=np.int64)
        if values is None
        else np.asarray(values, dtype=np.int64).reshape(-1)
    )
    if segment.shape != (n,):
        raise TraceValidationError(f"{where}: segment must have one entry per scan")
    for s in np.unique(segment):
        t = times[segment == s]
        if (np.diff(t) <= 0).any():
            raise TraceValidationError(
                f"{where}: scan times must be strictly increasing within a walk (segment {s})"
            )
    return segment


def _checked_segment_names(values, name: str, n_seg: int, where: str) -> tuple:
    """``segment_names`` as a tuple of strings, at least one per segment; when none are given,
    the trace's ``name`` for a single walk, else ``name[k]`` for walk ``k``."""
    names = tuple(str(s) for s in values) or (
        (name,) if n_seg == 1 else tuple(f"{name}[{k}]" for k in range(n_seg))
    )
    if len(names) < n_seg:
        raise TraceValidationError(f"{where}: {len(names)} segment names for {n_seg} segments")
    return names


def _checked_truth(positions, interpolated, n: int, where: str):
    """``(positions, interpolated)``: (n, 2) float64 metres (a copy) and (n,) bool flags (None:
    all False), or ``(None, None)`` without positions (any ``interpolated`` is then dropped)."""
    if positions is None:
        return None, None
    positions = np.array(positions, dtype=np.float64)
    if positions.shape != (n, 2):
        raise TraceValidationError(f"{where}: positions must be (n, 2), got {positions.shape}")
    interpolated = (
        np.zeros(n, dtype=bool)
        if interpolated is None
        else np.asarray(interpolated, dtype=bool).reshape(-1)
    )
    if interpolated.shape != (n,):
        raise TraceValidationError(f"{where}: interpolated must have one flag per scan")
    return positions, interpolated


def _checked_splits(splits, split_labels, n: int, where: str) -> tuple[dict, dict]:
    """``(splits, labels)``: ``{str: (k,) int64 indices within 0..n-1}`` and ``{str: str}``, every
    label naming a split."""
    checked = {}
    for key, idx in dict(splits).items():
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise TraceValidationError(f"{where}: split '{key}' indexes outside 0..{n - 1}")
        checked[str(key)] = idx
    labels = {str(k): str(v) for k, v in dict(split_labels).items()}
    unknown = sorted(set(labels) - set(checked))
    if unknown:
        raise TraceValidationError(f"{where}: split_labels name no split: {unknown}")
    return checked, labels


def _checked_inertial(inertial, n_seg: int, where: str) -> tuple:
    """``inertial`` as a tuple of one :class:`InertialStreams` or None per walk, or ``()`` when
    none is given or every entry is None."""
    inertial = tuple(inertial or ())
    if inertial and len(inertial) != n_seg:
        raise TraceValidationError(f"{where}: {len(inertial)} inertial entries for {n_seg} walks")
    if any(s is not None and not isinstance(s, InertialStreams) for s in inertial):
        raise TraceValidationError(f"{where}: inertial entries must be InertialStreams or None")
    if inertial and all(s is None for s in inertial):
        inertial = ()
    return inertial


def _checked_floor(values, n: int, where: str) -> np.ndarray | None:
    """``floor`` as (n,) float64 whole floor numbers or NaN (a copy, flattened), or None."""
    if values is None:
        return None
    try:
        floor = np.array(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise TraceValidationError(f"{where}: floor is not numeric ({exc})") from None
    if floor.shape != (n,):
        raise TraceValidationError(f"{where}: {floor.shape[0]} floors for {n} scans")
    known = floor[~np.isnan(floor)]
    if not (np.isfinite(known).all() and (known == np.round(known)).all()):
        raise TraceValidationError(f"{where}: floor must hold whole floor numbers or NaN")
    return floor


def concatenate(traces: Sequence[ScanTrace], name: str | None = None) -> ScanTrace:
    """Join traces into one, each input becoming its own segment (walk).

    The AP set is the union of the inputs' APs (in order of first appearance); readings of APs a
    trace never heard are NaN. Ground truth is kept only when every input has it; floors are
    kept when any input has them (NaN for the scans of an input without).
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
        floor=(np.concatenate([t.floor if t.floor is not None else np.full(t.n_scans, np.nan)
                               for t in traces])
               if any(t.floor is not None for t in traces) else None),
        inertial=(tuple(s for t in traces for s in (t.inertial or (None,) * t.n_segments))
                  if any(t.inertial for t in traces) else ()),
    )
