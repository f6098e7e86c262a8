"""Simulated phone walks written as files a user has: ``walk.csv`` + ``walk.imu.csv``."""

from __future__ import annotations


def write_inertial(streams, path) -> None:
    """A walk's inertial streams (:class:`wifislam.data.inertial` streams) as ``walk.imu.csv``
    (``time,sensor,x,y,z,w``)."""
    lines = ["time,sensor,x,y,z,w"]
    for name, s in streams.present().items():
        for t, v in zip(s.times, s.values):
            if name == "orientation":  # stored (w, x, y, z); the CSV has x, y, z, w
                lines.append(f"{t:.17g},{name},{v[1]:.17g},{v[2]:.17g},{v[3]:.17g},{v[0]:.17g}")
            else:
                lines.append(f"{t:.17g},{name},{v[0]:.17g},{v[1]:.17g},{v[2]:.17g},")
    path.write_text("\n".join(lines) + "\n")
