"""The walks of a phone fit, prepared: their odometry and the starting map, in one frame.

:func:`prepare_walks` is the step that the DGLVM's odometry prior (:mod:`wifislam.models.dglvm`)
and the pose graph (:mod:`wifislam.models.graphslam`) share before they fit anything: each
walk's PDR track placed by :func:`.placement.place_walks_for_fit`, then the whole map moved
onto the anchors, if any (:func:`.vote.align_to_anchors`). What it has done is kept as it goes
(:mod:`.steps`), so that an interrupted placement resumes.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .odometry import Odometry
from .placement import place_walks_for_fit
from .steps import open_steps, placement_key
from .vote import align_to_anchors

__all__ = ["WalkSetup", "prepare_walks"]


@dataclasses.dataclass(frozen=True)
class WalkSetup:
    """What :func:`prepare_walks` found.

    odometry : the walks' :class:`~.odometry.Odometry` (its anchors and closures as given)
    start : (n, 2) the starting map, metres: every walk's PDR track rotated and translated; in
        the anchors' frame where the odometry has anchors
    heading : (W,) each walk's rotation from its PDR frame into the map, radians
    how : how the walks were placed, a phrase for the user ("by WiFi similarity ...")
    seconds : the wall-clock time the placement took
    """

    odometry: Odometry
    start: np.ndarray
    heading: np.ndarray
    how: str
    seconds: float

    @property
    def summary(self) -> str:
        """One line for the user: "26 walks placed by ... in 12.3 s"."""
        return f"{self.odometry.n_walks} walks placed {self.how} in {self.seconds:.1f} s"


def prepare_walks(rssi, odo: Odometry, placement: str = "path_loss", *, anchor=None,
                  closures=None, refine=None) -> WalkSetup:
    """The starting map of the walks of ``odo``.

    rssi : (n, p) dBm of the scans (NaN = not heard); odo : their odometry (``odo.segment``
    gives the walks, ``odo.positions()`` each walk's PDR track; its anchors, if any, fix the
    frame). ``placement``, ``anchor`` (the walk that stays put), ``closures`` (the WiFi
    closures, when already computed) and ``refine`` are
    :func:`.placement.place_walks_for_fit`'s. Its steps are kept where the caller keeps them
    (:func:`.steps.keeping_steps`), and an interrupted placement resumes from them.
    """
    t0 = time.perf_counter()
    tracks = odo.positions()
    steps = open_steps(placement_key(
        rssi, tracks, odo.segment, np.zeros((0, 2)) if closures is None else closures,
        placement=placement, anchor=anchor, refine=refine is not None))
    placed = steps.get("placed")
    if placed is not None:
        X, how = placed["X"], str(placed["how"])
        angles = dict(zip(placed["walks"].tolist(), placed["angles"].tolist()))
    else:
        X, angles, how = place_walks_for_fit(rssi, tracks, odo.segment, placement,
                                             anchor=anchor, closures=closures,
                                             refine=refine, steps=steps)
        steps.record("placed", X=X, how=how, walks=np.array(list(angles), np.int64),
                     angles=np.array(list(angles.values()), float))
    heading = np.zeros(odo.n_walks)
    for w, a in angles.items():
        heading[w] = a
    X, heading = align_to_anchors(X, heading, odo)
    return WalkSetup(odo, X, heading, how, time.perf_counter() - t0)
