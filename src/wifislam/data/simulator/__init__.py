"""A building-floor WiFi simulator, calibrated to the University of Washington robot data.

The simulator produces :class:`~wifislam.data.trace.ScanTrace` objects with ground truth, for tests,
demos and experiments where the truth must be known. One concept per module:

* :mod:`.floor`: the floor (:class:`Floor`): corridors, walls, rooms, AP placement and the route of
  one lap; the standard layouts of :func:`make_floor` (``"loop"``, ``"two_loops"``, ``"grid"``),
  :func:`floor_from_corridors`, :func:`default_floor`, :func:`demo_floor`.
* :mod:`.radio`: the radio model, what turns positions into RSSI: log-distance path loss with wall
  (:func:`wall_crossings`) and floor losses, a shadowing field per AP, and the observation (noise,
  rounding, sensitivity floor, strongest-APs cap).
* :mod:`.walk`: the walk along the route: laps, speed, lateral wander, scan times.
* :mod:`.imu`: the phone IMU of a walk (``simulate(..., imu=True)``): steps with Weinberg-consistent
  accelerations, the phone's attitude (flat or upright), a gyroscope with bias and an orientation
  sensor with a magnetic offset and disturbance; its parameters in :data:`IMU_DEFAULTS`.
* :mod:`.simulation`: the seeds and the traces: :func:`simulate`, :func:`simulate_readings`,
  :func:`demo_trace`.
* :mod:`.calibration`: the UW targets (:data:`UW_CALIBRATION`) and :func:`calibration_report`.

Every name below is importable from ``wifislam.data.simulator`` itself.
"""

from .calibration import UW_CALIBRATION, calibration_report
from .floor import Floor, default_floor, demo_floor, floor_from_corridors, make_floor
from .imu import IMU_DEFAULTS
from .radio import wall_crossings
from .simulation import demo_trace, simulate, simulate_readings

__all__ = [
    "Floor",
    "make_floor",
    "floor_from_corridors",
    "default_floor",
    "demo_floor",
    "simulate",
    "simulate_readings",
    "demo_trace",
    "wall_crossings",
    "calibration_report",
    "UW_CALIBRATION",
    "IMU_DEFAULTS",
]
