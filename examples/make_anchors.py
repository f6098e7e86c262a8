"""Write an anchors file (``trace,time,x,y``) from the surveyed landmarks of one IPIN walk.

An anchor is a place and a moment a user knows: "at 61.2 s into the walk I was at the
entrance". The IPIN 2023 logfiles mark such moments (``POSI`` lines: the walker pressed a button
on reaching a marked spot), so this script takes a few of one walk's landmarks as the anchors of
``wifislam fit --anchors``: the first one, the one farthest from it and the one farthest from the
line through those two (the three spread out, so they fix the map's rotation well), each with a
WiFi scan within ``--max-gap`` seconds. Positions are metres east and north of the logfile
loader's default origin (the first landmark rounded to 0.01 degree: the frame every logfile of
the building shares, :mod:`wifislam.data.formats.ipin`), so a fit with these anchors is in the
same frame as the walks' ground truth.

    python examples/make_anchors.py \\
        ../shared/data/ipin2023_track3/logfiles/IPIN2023_T3_TrainingTrial02_repetition01.txt.gz \\
        --out examples/ipin-route02-anchors.csv

writes the file the README's quick start uses (``tests/test_examples.py`` checks that it
regenerates it byte for byte).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import wifislam
from wifislam.data.formats.ipin import default_origin, project, read_landmarks


def pick(xy: np.ndarray, usable: np.ndarray, count: int) -> list[int]:
    """Indices of ``count`` spread-out landmarks among the ``usable`` ones, in time order."""
    idx = list(np.flatnonzero(usable))
    if len(idx) < count:
        raise SystemExit(f"only {len(idx)} landmarks have a scan close enough; need {count}")
    chosen = [idx[0]]
    while len(chosen) < count:
        if len(chosen) == 1:
            score = [np.linalg.norm(xy[i] - xy[chosen[0]]) for i in idx]
        else:  # distance from the line through the first two
            a, b = xy[chosen[0]], xy[chosen[1]]
            d = (b - a) / np.linalg.norm(b - a)
            score = [abs(d[0] * (xy[i] - a)[1] - d[1] * (xy[i] - a)[0]) if i not in chosen
                     else -1.0 for i in idx]
        chosen.append(idx[int(np.argmax(score))])
    return sorted(chosen)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logfile", type=Path, help="an IPIN GetSensorData logfile (.txt or .gz)")
    parser.add_argument("--out", type=Path, required=True, help="the anchors CSV to write")
    parser.add_argument("--count", type=int, default=3, help="number of anchors (default 3)")
    parser.add_argument("--max-gap", type=float, default=2.0,
                        help="most seconds between a landmark and a scan (default 2)")
    args = parser.parse_args(argv)

    trace = wifislam.load(args.logfile)
    name = trace.segment_names[0]
    lm = read_landmarks(args.logfile)
    xy = project(lm.lat, lm.lon, default_origin(lm.lat[0], lm.lon[0]))
    gap = np.min(np.abs(trace.times[None, :] - lm.times[:, None]), axis=1)
    chosen = pick(xy, gap <= args.max_gap, args.count)
    rows = [f"{name},{lm.times[i]:.4f},{xy[i, 0]:.2f},{xy[i, 1]:.2f}" for i in chosen]
    text = ("# anchors for wifislam fit --anchors: surveyed landmarks "
            f"{', '.join(str(int(lm.counter[i])) for i in chosen)} of {name}\n"
            "# written by examples/make_anchors.py; x, y: metres east, north of the IPIN "
            "loader's origin\n"
            "trace,time,x,y\n" + "\n".join(rows) + "\n")
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out}: {len(rows)} anchors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
