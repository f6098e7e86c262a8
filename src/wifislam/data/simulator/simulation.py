"""Simulated traces: a floor, its radio environment and walks, put together with their seeds.

Randomness: ``seed`` feeds a :class:`numpy.random.SeedSequence` whose independent children draw the
radio environment (the shadowing fields), the readings of :func:`simulate_readings` and each walk
with its noise, through :func:`numpy.random.default_rng`. So the same seed gives bit-identical
traces, every walk of one seed sees the same radio environment, and walk ``k`` does not depend on
how many walks are simulated. The floor (AP positions and powers) has its own ``seed`` in
:func:`~.floor.make_floor`. The simulated IMU (``imu=True``, :mod:`.imu`) draws from generators of
its own, ``SeedSequence(seed, spawn_key=(_IMU_KEY, j))`` (``j = 0``: the magnetic disturbance field
of the floor, ``j = 1 + k``: walk ``k``), apart from the WiFi streams: with or without it every
WiFi reading, time and position is the same.

Splits: a multi-lap walk gets ``train`` = first lap and ``test`` = the other laps, like the UW data;
a single lap (or less) gets its first and second halves.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..inertial import InertialStreams
from ..trace import ScanTrace, concatenate as _concatenate
from .floor import Floor, default_floor, demo_floor
from .imu import _inertial, _MagneticField, imu_params as _imu_params
from .radio import _OBS_DEFAULTS, _RADIO_DEFAULTS, _Environment, _observe
from .walk import _walk

__all__ = ["simulate", "simulate_readings", "demo_trace"]


def _streams(seed: int, n: int) -> list[np.random.Generator]:
    """Independent generators: [environment, readings, walk 0, walk 1, ...]."""
    return [np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(2 + n)]


#: The first spawn-key word of the IMU generators (module docstring): apart from ``spawn(2 + n)``.
_IMU_KEY = 0x494D55  # "IMU"


def _imu_stream(seed: int, j: int) -> np.random.Generator:
    """The IMU generator ``j`` (0: the floor's magnetic field; 1 + k: walk k)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_IMU_KEY, j)))


def _walk_inertial(path, seed: int, k: int, rate_hz: float, params: dict,
                   field: _MagneticField | None = None) -> tuple[InertialStreams, dict]:
    """Walk ``k``'s inertial streams and their truth (:func:`.imu._inertial`)."""
    field = _MagneticField(_imu_stream(seed, 0)) if field is None else field
    return _inertial(path, field, _imu_stream(seed, 1 + k), rate_hz, params)


def simulate(floor: Floor | None = None, *, laps: float = 2, n_traces: int = 1, seed: int = 0,
             scan_interval: float = 1.5, speed: float = 0.385, speed_jitter: float = 0.1,
             interval_jitter: float = 0.01, lateral_std: float = 0.3,
             path_loss_exponent: float = 2.4, wall_loss_db: float = 2.0,
             shadowing_std: float = 5.0, shadowing_length: float = 3.5, noise_std: float = 2.4,
             floor_dbm: float = -90.0, clip_below_db: float = 0.0,
             max_aps_per_scan: int | None = 15, quantize: bool = True,
             concatenate: bool = False, name: str | None = None, imu: bool = False,
             imu_rate_hz: float = 50.0, imu_params: dict | None = None) -> ScanTrace | list[ScanTrace]:
    """Simulate WiFi scans of walks round a floor, with ground truth.

    Parameters
    ----------
    floor : Floor, optional
        The floor (default :func:`default_floor`, the UW-like 20 x 37 m loop with 30 APs).
    laps : float
        Laps of the floor's route per walk (the walk ends when they are done).
    n_traces : int
        Number of walks. Walk 0 starts at the route's start going forward; the others start at a
        random point in a random direction. All walks see the same radio environment.
    seed : int
        Seed of everything random except the floor (see the module docstring).
    scan_interval, interval_jitter : float
        Mean time between scans and the std of its jitter, seconds.
    speed, speed_jitter : float
        Mean speed in m/s (default: the UW robot's pace, 2 laps = ~394 scans; a person walks at
        ~0.5-1.2 m/s) and the relative std of its slow variation.
    lateral_std : float
        Std of the smooth sideways wander about the corridor centre line, metres.
    path_loss_exponent, wall_loss_db : float
        Log-distance exponent ``n`` and the loss per wall crossed, dB.
    shadowing_std, shadowing_length : float
        Std (dB) and length scale (m) of the per-AP shadowing field.
    noise_std : float
        Std of the i.i.d. measurement noise per reading, dB.
    floor_dbm : float
        Sensitivity floor: weaker readings are not heard (NaN).
    clip_below_db : float
        Readings up to this many dB below the floor are reported at the floor instead of missing.
    max_aps_per_scan : int or None
        Keep only the strongest ``k`` APs of each scan (default 15, like the UW device); None: all.
    quantize : bool
        Round readings to integer dBm.
    concatenate : bool
        With ``n_traces > 1``: return one trace with one segment per walk (splits ``train`` = walk 0,
        ``test`` = the others) instead of a list of traces.
    name : str, optional
        Trace name (default ``"sim-<floor name>-s<seed>"``; walks of a list get ``-w<k>``).
    imu : bool
        Give every walk a simulated phone IMU (:mod:`.imu`): ``trace.inertial`` holds one
        :class:`~wifislam.data.inertial.InertialStreams` per walk (accelerometer, gyroscope,
        orientation, magnetometer), from the first to the last scan on the scans' clock, made from
        the walk's true path. Default False: no streams (and nothing else changes with it). The
        default ``speed`` is the UW robot's, slower than a person: for a walker use ~0.6-1.3 m/s.
    imu_rate_hz : float
        Sampling rate of the streams (default 50 Hz, a phone's usual; at least 10).
    imu_params : dict, optional
        Overrides of the IMU model's parameters, :data:`~.imu.IMU_DEFAULTS` (step length and its
        spread, Weinberg K, heading offset, magnetic disturbance, gyro bias, noise levels, poses;
        their values and sources are in :mod:`.imu`).

    Returns
    -------
    ScanTrace, or a list of ``n_traces`` ScanTraces when ``n_traces > 1`` and not ``concatenate``.
    Each walk's splits are ``train`` = first lap and ``test`` = the rest (halves for one lap).
    """
    floor = default_floor() if floor is None else floor
    if n_traces < 1:
        raise ValueError("n_traces must be at least 1")
    if laps <= 0 or speed <= 0 or scan_interval <= 0:
        raise ValueError("laps, speed and scan_interval must be positive")
    if imu:
        params = _imu_params(imu_params)
        if not (np.isfinite(imu_rate_hz) and imu_rate_hz >= 10.0):
            raise ValueError("imu_rate_hz must be at least 10 Hz")
        field = _MagneticField(_imu_stream(seed, 0))
    elif imu_params is not None:
        _imu_params(imu_params)  # unknown keys are an error even when unused
    rngs = _streams(seed, n_traces)
    env = _Environment(floor, rngs[0], path_loss_exponent=path_loss_exponent, wall_loss_db=wall_loss_db,
                       shadowing_std=shadowing_std, shadowing_length=shadowing_length)
    base = name or f"sim-{floor.name}-s{seed}"
    traces = []
    for k in range(n_traces):
        rng = rngs[2 + k]
        times, xy, lap, path = _walk(floor, rng, laps=laps, speed=speed, speed_jitter=speed_jitter,
                                     scan_interval=scan_interval, interval_jitter=interval_jitter,
                                     lateral_std=lateral_std, random_start=k > 0, path=True)
        rssi = _observe(env.mean_rssi(xy), rng, noise_std=noise_std, floor_dbm=floor_dbm,
                        clip_below_db=clip_below_db, max_aps_per_scan=max_aps_per_scan,
                        quantize=quantize)
        n = len(times)
        if lap.max() >= 1:
            splits = {"train": np.flatnonzero(lap == 0), "test": np.flatnonzero(lap >= 1)}
            labels = {"train": "lap 1", "test": "laps 2+" if lap.max() >= 2 else "lap 2"}
        else:
            splits = {"train": np.arange(n // 2), "test": np.arange(n // 2, n)}
            labels = {"train": "first half", "test": "second half"}
        traces.append(ScanTrace(
            rssi=rssi, times=times, ap_ids=floor.ap_ids, positions=xy,
            interpolated=np.zeros(n, dtype=bool),
            name=base if n_traces == 1 else f"{base}-w{k}",
            source=(f"wifislam.simulate(floor={floor.name!r}, seed={seed}"
                    + (", imu=True)" if imu else ")")),
            format="simulated", splits=splits, split_labels=labels,
            inertial=((_walk_inertial(path, seed, k, float(imu_rate_hz), params, field)[0],)
                      if imu else ()),
        ))
    if n_traces == 1:
        return traces[0]
    if not concatenate:
        return traces
    joined = _concatenate(traces, name=base)
    n0 = traces[0].n_scans
    return dataclasses.replace(joined, splits={"train": np.arange(n0), "test": np.arange(n0, joined.n_scans)},
                               split_labels={"train": "walk 1", "test": "the other walks"})


def simulate_readings(floor: Floor | None, points, repeats: int = 1, *, seed: int = 0,
                      **params) -> np.ndarray:
    """Readings at fixed ``points``: a (repeats, n, p) array, NaN where not heard.

    The radio environment is the one :func:`simulate` uses with the same ``seed`` and radio
    parameters (``path_loss_exponent``, ``wall_loss_db``, ``shadowing_std``, ``shadowing_length``);
    every repeat draws fresh measurement noise (``noise_std``, ``floor_dbm``, ``clip_below_db``,
    ``max_aps_per_scan``, ``quantize`` as in :func:`simulate`). Useful to measure the noise level
    or to build a fingerprint database.
    """
    floor = default_floor() if floor is None else floor
    unknown = set(params) - set(_RADIO_DEFAULTS) - set(_OBS_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown parameters {sorted(unknown)}")
    radio = {**_RADIO_DEFAULTS, **{k: v for k, v in params.items() if k in _RADIO_DEFAULTS}}
    obs = {**_OBS_DEFAULTS, **{k: v for k, v in params.items() if k in _OBS_DEFAULTS}}
    rngs = _streams(seed, 0)
    env = _Environment(floor, rngs[0], **radio)
    mean = env.mean_rssi(points)
    return _observe(np.broadcast_to(mean, (int(repeats),) + mean.shape), rngs[1], **obs)


def demo_trace(seed: int = 0, imu: bool = False) -> ScanTrace:
    """A small simulated trace for ``wifislam demo``: two laps of :func:`demo_floor` (12 x 22 m,
    24 APs) at a walking pace of 0.6 m/s, ~150 scans; ``train`` = lap 1, ``test`` = lap 2. With
    ``imu=True`` the walk carries simulated inertial streams at 50 Hz (:mod:`.imu`; ~0.1 s more)."""
    return simulate(demo_floor(), laps=2, seed=seed, speed=0.6, name=f"demo-s{seed}", imu=imu)
