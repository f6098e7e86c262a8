"""Accuracy of pedestrian dead reckoning alone (``wifislam.walks.pdr``) on the shared phone data.

For every walk of ILC 2.0 site 2 floors F4 and F5 (``imu_wifi/*.txt.gz``) and of IPIN 2023 track 3
(``logfiles/*.txt.gz``): run :func:`wifislam.walks.pdr.pdr` on the walk's inertial streams, take the
track's positions at the ground-truth times (ILC ``TYPE_WAYPOINT`` lines; IPIN ``POSI`` landmarks,
converted to local metres by an equirectangular projection about the walk's first landmark, Earth
radius 6 371 008.8 m), align them to the truth by the best **rigid** transform (rotation and
translation, no scale, no reflection: ``umeyama(..., with_scale=False, allow_reflection=False)``),
and report the median and 90th percentile of the point errors per data set (pooled over the
walks' truth points) and overall. Walks with fewer than 2 truth points are skipped.

The rigid alignment removes the unknown map-frame rotation and start point, which a model learns;
the step length is *not* rescaled per walk, so length errors count.

F4 is the training set (``WEINBERG_K``, ``CADENCE_EXPONENT``, ``CADENCE_WINDOW`` and ``TAU_S`` were
chosen on it with ``--tune``); F5 and IPIN are held out. Targets: median <= 2.0 m and p90 <= 3.5 m on each of F4, F5, IPIN.

The inertial streams come from ``wifislam.load(path).inertial`` when the loader provides them, the
IPIN landmarks from ``wifislam.data.formats.ipin.read_landmarks`` and ``project`` (about each
walk's first landmark); otherwise (``--no-loader``, or an older package) from the short readers
below. ILC waypoints always come from the reader below (the loader gives positions at scan times). IPIN's inertial
samples are timed by their ``SensorTimestamp`` (accurate intervals) shifted onto the app clock of
the landmarks by the median ``AppTimestamp - SensorTimestamp`` of each stream.

Run from the repository root::

    /work/venv/bin/python benchmarks/pdr_accuracy.py                  # the table (~15 s)
    /work/venv/bin/python benchmarks/pdr_accuracy.py --heading gyro   # another heading source
    /work/venv/bin/python benchmarks/pdr_accuracy.py --tune           # choose K, tau, noise on F4
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from wifislam.data.inertial import InertialStreams, Stream  # noqa: E402
from wifislam.walks.pdr import (CADENCE_EXPONENT, CADENCE_WINDOW, HEADINGS, LENGTH_SD, TAU_S,
                                WEINBERG_K, displacements_at, pdr, positions_at)
from wifislam.errors import WifiSlamError  # noqa: E402
from wifislam.evaluation.metrics import umeyama  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / ".." / "shared" / "data"
DATASETS = {
    "F4": ("ilc2_site2_F4/imu_wifi", "ilc"),
    "F5": ("ilc2_site2_F5/imu_wifi", "ilc"),
    "IPIN": ("ipin2023_track3/logfiles", "ipin"),
}
EARTH_RADIUS_M = 6_371_008.8
TARGET_MEDIAN, TARGET_P90 = 2.0, 3.5


# ----------------------------------------------------------------------------- readers


def _streams(columns: dict[str, list]) -> InertialStreams:
    """{name: [(t, values...)]} -> InertialStreams (samples sorted by time)."""
    out = {}
    for name, rows in columns.items():
        if not rows:
            continue
        a = np.asarray(rows, dtype=np.float64)
        a = a[np.argsort(a[:, 0], kind="stable")]
        out[name] = Stream(a[:, 0], a[:, 1:])
    return InertialStreams(**out)


def _quaternion(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Android rotation vector (x, y, z) -> unit quaternion (w, x, y, z)."""
    n2 = x * x + y * y + z * z
    if n2 > 1.0:
        s = 1.0 / math.sqrt(n2)
        return 0.0, x * s, y * s, z * s
    w = math.sqrt(1.0 - n2)
    s = 1.0 / math.sqrt(w * w + n2)
    return w * s, x * s, y * s, z * s


def read_ilc(path) -> tuple[InertialStreams, np.ndarray, np.ndarray]:
    """An ILC 2.0 ``imu_wifi`` file -> (streams, waypoint times (w,), waypoints (w, 2) metres)."""
    cols = {"accel": [], "gyro": [], "orientation": [], "magnet": []}
    wp = []
    kinds = {"TYPE_ACCELEROMETER": "accel", "TYPE_GYROSCOPE": "gyro",
             "TYPE_MAGNETIC_FIELD": "magnet"}
    with gzip.open(path, "rt", encoding="utf-8", errors="replace") as f:
        for line in f:
            if line.startswith("#"):
                continue
            p = line.rstrip("\n").split("\t")
            if len(p) < 4:
                continue
            kind = p[1]
            t = int(p[0]) * 1e-3
            if kind in kinds:
                cols[kinds[kind]].append((t, float(p[2]), float(p[3]), float(p[4])))
            elif kind == "TYPE_ROTATION_VECTOR":
                cols["orientation"].append((t, *_quaternion(float(p[2]), float(p[3]), float(p[4]))))
            elif kind == "TYPE_WAYPOINT":
                wp.append((t, float(p[2]), float(p[3])))
    wp = np.asarray(wp, dtype=np.float64).reshape(-1, 3)
    return _streams(cols), wp[:, 0], wp[:, 1:]


def read_ipin(path) -> tuple[InertialStreams, np.ndarray, np.ndarray]:
    """An IPIN 2023 track 3 log -> (streams, landmark times (w,), landmarks (w, 2) local metres).

    Inertial samples are timed by ``SensorTimestamp + median(AppTimestamp - SensorTimestamp)`` of
    their stream; ``AHRS`` quaternion columns ``q2, q3, q4`` are the Android rotation vector's
    ``x, y, z``. Landmarks: equirectangular projection about the first landmark.
    """
    raw = {"accel": [], "gyro": [], "orientation": [], "magnet": []}
    kinds = {"ACCE": "accel", "GYRO": "gyro", "MAGN": "magnet", "AHRS": "orientation"}
    posi = []
    with gzip.open(path, "rt", encoding="utf-8", errors="replace") as f:
        for line in f:
            p = line.split(";")
            kind = p[0]
            if kind in kinds:
                app, sensor = float(p[1]), float(p[2])
                if kind == "AHRS":
                    vals = _quaternion(float(p[6]), float(p[7]), float(p[8]))
                elif kind == "MAGN":
                    vals = tuple(float(v) for v in p[3:7] if v != "")[:3]
                else:
                    vals = (float(p[3]), float(p[4]), float(p[5]))
                raw[kinds[kind]].append((app, sensor, *vals))
            elif kind == "POSI":
                posi.append((float(p[1]), float(p[3]), float(p[4])))
    cols = {}
    for name, rows in raw.items():
        if rows:
            a = np.asarray(rows, dtype=np.float64)
            offset = np.median(a[:, 0] - a[:, 1])
            cols[name] = [(s + offset, *v) for s, *v in a[:, 1:].tolist()]
    posi = np.asarray(posi, dtype=np.float64).reshape(-1, 3)
    lat0, lon0 = np.radians(posi[0, 1]), np.radians(posi[0, 2])
    xy = np.column_stack([
        EARTH_RADIUS_M * math.cos(lat0) * (np.radians(posi[:, 2]) - lon0),
        EARTH_RADIUS_M * (np.radians(posi[:, 1]) - lat0),
    ])
    return _streams(cols), posi[:, 0], xy


def _loader_streams(path) -> InertialStreams | None:
    """``wifislam.load(path).inertial[0]`` when the package's loader gives inertial streams."""
    try:
        import wifislam

        with warnings.catch_warnings():  # the loaders' notes on repeated readings, stale scans
            warnings.simplefilter("ignore")
            trace = wifislam.load(path)
    except (WifiSlamError, ImportError, OSError):
        return None
    inertial = tuple(getattr(trace, "inertial", ()) or ())
    return inertial[0] if inertial and inertial[0] is not None else None


def _ipin_landmarks(path, t, truth) -> tuple[np.ndarray, np.ndarray]:
    """The package's IPIN landmark reader and projection (about the first landmark), when there."""
    try:
        from wifislam.data.formats.ipin import project, read_landmarks
    except ImportError:
        return t, truth
    lm = read_landmarks(path)
    if lm.times.size == 0:
        return t, truth
    return np.asarray(lm.times, dtype=np.float64), project(lm.lat, lm.lon, (lm.lat[0], lm.lon[0]))


def load_walks(data: Path, names, use_loader: bool = True) -> dict[str, list[dict]]:
    """{dataset: [{"name", "streams", "t", "truth", "source"}]} for the data sets present."""
    walks = {}
    for ds in names:
        folder, kind = DATASETS[ds]
        files = sorted((data / folder).glob("*.txt.gz"))
        if not files:
            print(f"# {ds}: no files in {data / folder}, skipped", file=sys.stderr)
            continue
        out = []
        for path in files:
            streams, t, truth = (read_ilc if kind == "ilc" else read_ipin)(path)
            source = "reader"
            if use_loader:
                loaded = _loader_streams(path)
                if loaded is not None and loaded.accel is not None:
                    streams, source = loaded, "wifislam.load"
                if kind == "ipin":
                    t, truth = _ipin_landmarks(path, t, truth)
            out.append(dict(name=path.name.split(".")[0], streams=streams, t=t, truth=truth,
                            source=source))
        walks[ds] = out
    return walks


# ----------------------------------------------------------------------------- evaluation


def rigid_errors(est, truth) -> tuple[np.ndarray, np.ndarray]:
    """Point errors (w,) after the best rigid alignment of ``est`` (w, 2) to ``truth``; and R."""
    tf = umeyama(est, truth, with_scale=False, allow_reflection=False)
    return np.linalg.norm(tf.apply(est) - truth, axis=1), tf.rotation


def evaluate(walks: list[dict], **options) -> list[dict]:
    """Per walk: errors at the truth points, PDR and truth path lengths, step count."""
    rows = []
    for w in walks:
        if len(w["t"]) < 2:
            continue
        track = pdr(w["streams"], **options)
        est = positions_at(track, w["t"])
        err, rot = rigid_errors(est, w["truth"])
        tf = umeyama(est, w["truth"], with_scale=True, allow_reflection=False)
        # the noise model: displacements between consecutive truth times vs their variance
        d, var = displacements_at(track, w["t"], var_floor=0.0)
        e2 = np.sum((d[1:] @ rot.T - np.diff(w["truth"], axis=0)) ** 2, axis=1)
        span = (track.step_times >= w["t"][0]) & (track.step_times <= w["t"][-1])
        rows.append(dict(
            name=w["name"], errors=err, n=len(err), scale=tf.scale,
            scaled_errors=np.linalg.norm(tf.apply(est) - w["truth"], axis=1),
            e2=e2, var2=2.0 * var[1:],
            pdr_m=float(np.linalg.norm(np.diff(est, axis=0), axis=1).sum()),
            steps_m=float(track.step_lengths[span].sum()),
            truth_m=float(np.linalg.norm(np.diff(w["truth"], axis=0), axis=1).sum()),
            steps=int(span.sum()), seconds=float(w["t"][-1] - w["t"][0]),
        ))
    return rows


def summary(rows: list[dict]) -> dict:
    e = np.concatenate([r["errors"] for r in rows]) if rows else np.zeros(0)
    es = np.concatenate([r["scaled_errors"] for r in rows]) if rows else np.zeros(0)
    e2 = np.concatenate([r["e2"] for r in rows]) if rows else np.zeros(0)
    v2 = np.concatenate([r["var2"] for r in rows]) if rows else np.zeros(0)
    return dict(
        scaled_median=float(np.median(es)) if es.size else float("nan"),
        scaled_p90=float(np.percentile(es, 90)) if es.size else float("nan"),
        scale_median=float(np.median([r["scale"] for r in rows])) if rows else float("nan"),
        noise_ratio=float(e2.mean() / max(v2.mean(), 1e-12)) if e2.size else float("nan"),
        walks=len(rows), points=int(e.size),
        median=float(np.median(e)) if e.size else float("nan"),
        p90=float(np.percentile(e, 90)) if e.size else float("nan"),
        mean=float(e.mean()) if e.size else float("nan"),
        dist_ratio=float(sum(r["steps_m"] for r in rows)
                         / max(sum(r["truth_m"] for r in rows), 1e-9)),
        steps_per_s=float(sum(r["steps"] for r in rows)
                          / max(sum(r["seconds"] for r in rows), 1e-9)),
    )


def table(results: dict[str, dict], options: dict, sources: dict | None = None) -> str:
    lines = [
        f"PDR alone, rigid alignment per walk (heading={options['heading']}, K={options['k']}, "
        f"cadence b={options['cadence_exponent']} over {options['cadence_window']} steps, "
        f"tau={options['tau_s']} s)",
        *([f"inertial streams from: {sources}"] if sources else []),
        "",
        "| data set | walks | points | median m | p90 m | mean m | target | steps/truth dist | steps/s "
        "| median / p90 m, scale fitted (median scale) | noise ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for ds, s in results.items():
        ok = s["median"] <= TARGET_MEDIAN and s["p90"] <= TARGET_P90
        target = "" if ds == "all" else ("PASS" if ok else "FAIL")
        lines.append(f"| {ds} | {s['walks']} | {s['points']} | {s['median']:.2f} | {s['p90']:.2f} | "
                     f"{s['mean']:.2f} | {target} | {s['dist_ratio']:.2f} | {s['steps_per_s']:.2f} | "
                     f"{s['scaled_median']:.2f} / {s['scaled_p90']:.2f} ({s['scale_median']:.2f}) | "
                     f"{s['noise_ratio']:.2f} |")
    lines += [
        "",
        "median, p90, mean: point errors at the truth times after the best rigid alignment of each "
        "walk; steps/truth dist: summed step lengths over the truth path length; scale fitted: the "
        "same with a per-walk scale in the alignment (what a model that learns the walk's step scale "
        "could reach); noise ratio: mean squared error of the displacements between consecutive "
        "truth points (rotated by the walk's alignment) over the mean predicted by "
        "displacements_at (2 var): ~1 when the noise model fits (ILC: plus the waypoints' own noise).",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- tuning (F4 only)


CADENCE_WINDOWS = (0, 1, 5, 9, 17, 33)


def tune(walks: list[dict]) -> None:
    """Grid search of K and tau, then of the step-length model, then the displacement noise model.

    The step-length model (K, cadence exponent b, smoothing window) is searched at the default
    heading and tau. K only scales a track (``positions`` are linear in K), so each (heading, tau) runs PDR once
    with K = 1 and the grid over K rescales. K is chosen by the mean point error (smoother in K
    than the median); the table gives the median and p90 at that K.
    """
    ks = np.round(np.arange(0.30, 0.521, 0.01), 3)
    walks = [w for w in walks if len(w["t"]) >= 2]
    best = None
    fused = {}  # tau -> per-walk errors at the tau's best K
    print("| heading | tau s | best K | mean m | median m | p90 m |\n|---|---|---|---|---|---|")
    for heading, taus in (("orientation", [None]), ("gyro", [None]),
                          ("fused", [3.0, 10.0, 20.0, 30.0, 45.0, 60.0, 100.0, 300.0])):
        for tau in taus:
            opts = dict(heading=heading, k=1.0, **({} if tau is None else {"tau_s": tau}))
            est1 = [positions_at(pdr(w["streams"], **opts), w["t"]) for w in walks]
            scores = []
            for k in ks:
                e = np.concatenate([rigid_errors(k * e1, w["truth"])[0]
                                    for e1, w in zip(est1, walks)])
                scores.append((float(e.mean()), float(np.median(e)), float(np.percentile(e, 90)),
                               float(k)))
            mean, med, p90, k = min(scores)
            if heading == "fused":
                fused[tau] = [rigid_errors(k * e1, w["truth"])[0] for e1, w in zip(est1, walks)]
            print(f"| {heading} | {tau if tau else '-'} | {k:.2f} | {mean:.2f} | {med:.2f} "
                  f"| {p90:.2f} |")
            if heading == "fused" and (best is None or mean < best[0]):
                best = (mean, med, p90, k, tau)
    print(f"\nbest fused by mean error: K={best[3]:.2f} tau={best[4]} s "
          f"(mean {best[0]:.2f}, median {best[1]:.2f}, p90 {best[2]:.2f})")
    # one-standard-error rule: the shortest tau whose mean error is within one bootstrap standard
    # error (over walks) of the best tau's; F4's walks are short, so long taus are hardly told apart
    rng = np.random.default_rng(0)
    boot = rng.integers(0, len(walks), size=(500, len(walks)))
    ref = fused[best[4]]
    for tau in sorted(fused):
        diff = [np.concatenate([fused[tau][i] for i in b]).mean()
                - np.concatenate([ref[i] for i in b]).mean() for b in boot]
        mean_diff = np.concatenate(fused[tau]).mean() - best[0]
        print(f"  tau {tau:5.0f} s: mean error {mean_diff:+.3f} m vs the best, bootstrap se "
              f"{np.std(diff):.3f}{'  <- one-se choice' if mean_diff <= np.std(diff) else ''}")
        if mean_diff <= np.std(diff):
            break

    # the step-length model: K, the cadence exponent b and its smoothing window, at the default
    # heading; positions are linear in K, so each (window, b) runs PDR once with K = 1
    print("\n| cadence window | b | best K | mean m | median m | p90 m |\n|---|---|---|---|---|---|")
    ks = np.round(np.arange(0.30, 0.5001, 0.005), 4)
    length_best = None
    for window in CADENCE_WINDOWS:
        for b in np.round(np.arange(0.0, 1.601, 0.1), 2):
            est1 = [positions_at(pdr(w["streams"], k=1.0, cadence_exponent=b,
                                     cadence_window=window), w["t"]) for w in walks]
            mean, med, p90, k = min(
                (float(e.mean()), float(np.median(e)), float(np.percentile(e, 90)), float(k))
                for k in ks
                for e in [np.concatenate([rigid_errors(k * e1, w["truth"])[0]
                                          for e1, w in zip(est1, walks)])])
            print(f"| {window} | {b:.1f} | {k:.3f} | {mean:.3f} | {med:.2f} | {p90:.2f} |")
            if length_best is None or mean < length_best[0]:
                length_best = (mean, med, p90, k, b, window)
    mean, med, p90, k, b, window = length_best
    print(f"\nbest step-length model by mean error: K={k:.3f} b={b:.1f} window={window} "
          f"(mean {mean:.3f}, median {med:.2f}, p90 {p90:.2f})")

    # noise model: |R d_pdr - d_truth|^2 between consecutive waypoints (R: the walk's rigid
    # alignment) against sum L_i^2 and (sum L_i)^2 of the steps in between
    from wifislam.walks.pdr import _knots

    rows = []
    for w in walks:
        track = pdr(w["streams"])
        est = positions_at(track, w["t"])
        _, rot = rigid_errors(est, w["truth"])
        kt, kv = _knots(track)
        cum = np.stack([np.interp(w["t"], kt, kv[:, j]) for j in (2, 3)], axis=1)
        e2 = np.sum((np.diff(est, axis=0) @ rot.T - np.diff(w["truth"], axis=0)) ** 2, axis=1)
        rows.append(np.column_stack([e2, np.diff(cum, axis=0)]))
    e2, s2, s1 = np.concatenate(rows).T
    lsd2 = LENGTH_SD**2
    # |e|^2 = a + LENGTH_SD^2 s2 + c s1^2: a = twice the waypoints' own variance, c = heading var
    (a, c), *_ = np.linalg.lstsq(np.column_stack([np.ones_like(s1), s1**2]), e2 - lsd2 * s2,
                                 rcond=None)
    print(f"\nnoise model on F4 ({s1.size} waypoint intervals, median {np.median(s1):.1f} m walked):"
          f"\n  |e|^2 ~ {a:.2f} m^2 (waypoints' own noise, x2) + {LENGTH_SD:.2f}^2 sum L_i^2 "
          f"+ {c:.4f} (sum L_i)^2\n  -> heading sd {math.sqrt(max(c, 0)):.3f} rad "
          f"({math.degrees(math.sqrt(max(c, 0))):.1f} deg) common to the steps of an interval")
    c_all = (e2.mean() - lsd2 * s2.mean()) / np.mean(s1**2)
    print(f"  no intercept (all of |e|^2 counted as PDR error, conservative): heading sd "
          f"{math.sqrt(max(c_all, 0)):.3f} rad ({math.degrees(math.sqrt(max(c_all, 0))):.1f} deg)"
          f" <- the default HEADING_SD")
    for lo, hi in ((0, 4), (4, 8), (8, 15), (15, 1e9)):
        m = (s1 >= lo) & (s1 < hi)
        if m.any():
            pred = a + lsd2 * s2[m] + max(c, 0) * s1[m] ** 2
            print(f"  walked {lo}-{hi if hi < 1e9 else 'inf'} m: {m.sum()} intervals, mean |e|^2 "
                  f"{e2[m].mean():.2f}, predicted {pred.mean():.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data folder")
    ap.add_argument("--datasets", default="F4,F5,IPIN", help="comma-separated: F4, F5, IPIN")
    ap.add_argument("--heading", default="fused", choices=HEADINGS)
    ap.add_argument("--k", type=float, default=WEINBERG_K, help="Weinberg K")
    ap.add_argument("--cadence-exponent", type=float, default=CADENCE_EXPONENT,
                    help="b of the step length's cadence term (0: Weinberg alone)")
    ap.add_argument("--cadence-window", type=int, default=CADENCE_WINDOW,
                    help="steps over which the cadence term's step interval is smoothed")
    ap.add_argument("--tau", type=float, default=TAU_S, help="complementary filter tau, s")
    ap.add_argument("--no-loader", action="store_true", help="always use this script's readers")
    ap.add_argument("--tune", action="store_true", help="choose K, tau, noise model on F4 only")
    ap.add_argument("--per-walk", action="store_true", help="print each walk's errors")
    ap.add_argument("--json", type=Path, help="write the summary here")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    names = ["F4"] if args.tune else [d.strip() for d in args.datasets.split(",") if d.strip()]
    unknown = [d for d in names if d not in DATASETS]
    if unknown:
        ap.error(f"unknown data set(s) {unknown}; choose from {list(DATASETS)}")
    walks = load_walks(args.data, names, use_loader=not args.no_loader)
    sources = {ds: sorted({w["source"] for w in ws}) for ds, ws in walks.items()}
    print(f"# loaded {sum(map(len, walks.values()))} walks in {time.perf_counter() - t0:.0f} s; "
          f"inertial from {sources}", file=sys.stderr)
    if args.tune:
        tune(walks["F4"])
        return 0
    options = dict(heading=args.heading, k=args.k, tau_s=args.tau,
                   cadence_exponent=args.cadence_exponent, cadence_window=args.cadence_window)
    results, all_rows = {}, []
    for ds, ws in walks.items():
        rows = evaluate(ws, **options)
        all_rows += rows
        results[ds] = summary(rows)
        if args.per_walk:
            for r in rows:
                print(f"{ds} {r['name']}: n={r['n']} median {np.median(r['errors']):.2f} "
                      f"max {r['errors'].max():.2f} "
                      f"steps/truth {r['steps_m'] / max(r['truth_m'], 1e-9):.2f}")
    results["all"] = summary(all_rows)
    print(table(results, options, sources))
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    if args.json:
        args.json.write_text(json.dumps(dict(options=options, sources=sources, results=results),
                                        indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
