"""Floor numbers per scan: read from IPIN landmarks and ILC headers, kept by subset, split,
select_aps and concatenate, validated, and printed by ``wifislam info``."""

import warnings

import numpy as np
import pytest

from wifislam.data import ScanTrace, load
from wifislam.data.formats.ilc import floor_number
from wifislam.data.info import format_folder_info, format_info
from wifislam.data.trace import concatenate
from wifislam.errors import TraceValidationError

LAT0, LON0 = 49.4612, 11.1105


def ipin_text(landmarks, scans=15, dt=2.0, t_first=1.0):
    """A GetSensorData log: ``scans`` WiFi scans of 2 APs, ``dt`` s apart from ``t_first``, and
    the landmarks ``(t, lat, lon, floor)``; no inertial lines."""
    rows = []
    for k in range(scans):
        t = t_first + dt * k
        rows.append((t, 1, f"WIFI;{t:.4f};{t + 1000:.4f};s;aa:01;2437;-60"))
        rows.append((t, 1, f"WIFI;{t:.4f};{t + 1000:.4f};s;bb:01;2437;-{70 + k % 3}"))
    for c, (t, lat, lon, fl) in enumerate(landmarks, start=1):
        rows.append((t, 2, f"POSI;{t:.4f};{c};{lat:.9f};{lon:.9f};{fl};100"))
    rows.sort(key=lambda r: (r[0], r[1]))
    return ("% LogFile created by the 'GetSensorData' App for Android.\n"
            + "".join(r[2] + "\n" for r in rows))


#: floor 0 from t = 5 to 11 s, stairs, floor -1 from 17 to 25 s
TWO_FLOORS = [(5.0, LAT0, LON0, 0), (11.0, LAT0 + 1e-4, LON0, 0),
              (17.0, LAT0 + 1e-4, LON0, -1), (25.0, LAT0, LON0, -1)]


def load_quiet(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load(path, **options)


def test_ipin_scans_carry_the_floor_of_their_landmarks(tmp_path):
    path = tmp_path / "log.txt"
    path.write_text(ipin_text(TWO_FLOORS))
    trace = load_quiet(path)
    t = trace.times
    assert trace.floor.shape == (trace.n_scans,) and trace.floor.dtype == np.float64
    assert (trace.floor[t <= 11] == 0).all()  # before the first landmark: its floor
    assert (trace.floor[t >= 17] == -1).all()  # after the last landmark: its floor
    stairs = (t > 11) & (t < 17)
    assert stairs.any() and np.isnan(trace.floor[stairs]).all()
    assert np.isnan(trace.positions[stairs]).all()
    assert trace.floors == (-1, 0)
    assert trace.summary()["floors"] == [-1, 0]
    assert not trace.floor.flags.writeable
    lower = load_quiet(path, floor=-1)
    assert lower.floors == (-1,) and (lower.floor == -1).all()


def test_ipin_one_floor_and_no_landmarks(tmp_path):
    one = tmp_path / "one.txt"
    one.write_text(ipin_text(TWO_FLOORS[:2]))
    trace = load_quiet(one)
    assert trace.floors == (0,)
    none = tmp_path / "none.txt"
    none.write_text(ipin_text([]))
    trace = load_quiet(none)
    assert trace.floor is None and trace.floors == ()
    assert "floors" not in trace.summary()


ILC = ("#\tstartTime:1000000\n"
       "#\tSiteID:s\tSiteName:mall\tFloorId:f\tFloorName:{name}\n"
       "1000000\tTYPE_WAYPOINT\t0.0\t0.0\n"
       "1002000\tTYPE_WIFI\t\taa:01\t-50\t2437\t1001900\n"
       "1004000\tTYPE_WAYPOINT\t4.0\t8.0\n"
       "1004000\tTYPE_WIFI\t\taa:01\t-62\t2437\t1003900\n"
       "1006000\tTYPE_WIFI\t\taa:01\t-63\t2437\t1005900\n")


@pytest.mark.parametrize("name, number", [("F4", 4), ("B1", -1), ("f2", 2), ("2F", 2),
                                          ("1B", -1), ("LG", None), ("", None)])
def test_ilc_floor_from_the_header(tmp_path, name, number):
    assert floor_number(name) == number
    path = tmp_path / "traj.txt"
    path.write_text(ILC.format(name=name))
    trace = load(path)
    if number is None:
        assert trace.floor is None
    else:
        assert trace.floors == (number,) and (trace.floor == number).all()


def test_ilc_without_a_floor_name(tmp_path):
    path = tmp_path / "traj.txt"
    path.write_text("".join(line + "\n" for line in ILC.splitlines() if "FloorName" not in line))
    assert load(path).floor is None


def _trace(n=6, floor=None, name="w", t0=0.0):
    rng = np.random.default_rng(n)
    return ScanTrace(rssi=-60 - rng.random((n, 3)) * 10, times=t0 + np.arange(n, dtype=float),
                     ap_ids=("a", "b", "c"), positions=rng.random((n, 2)), name=name,
                     floor=floor)


def test_subset_split_select_and_concatenate_keep_the_floors():
    fl = np.array([0, 0, np.nan, 1, 1, 1])
    t = _trace(floor=fl)
    np.testing.assert_array_equal(t.subset([0, 2, 4]).floor, [0, np.nan, 1])
    np.testing.assert_array_equal(t.subset(fl == 1).floor, [1, 1, 1])
    halves = t.with_halves()
    np.testing.assert_array_equal(halves.train.floor, [0, 0, np.nan])
    np.testing.assert_array_equal(halves.test.floor, fl[3:])
    np.testing.assert_array_equal(t.select_aps(["c", "a", "z"]).floor, fl)
    both = concatenate([t, _trace(4, floor=[2, 2, 2, 2], name="v")])
    np.testing.assert_array_equal(both.floor, np.r_[fl, 2, 2, 2, 2])
    assert both.floors == (0, 1, 2)
    mixed = concatenate([_trace(3, name="x"), t])  # one walk without floors: NaN there
    np.testing.assert_array_equal(mixed.floor, np.r_[np.nan, np.nan, np.nan, fl])
    assert concatenate([_trace(3, name="x"), _trace(4, name="y")]).floor is None


def test_a_trace_without_floors_is_as_before():
    t = _trace()
    assert t.floor is None and t.floors == ()
    assert "floors" not in t.summary()
    assert "floors" not in format_info(t)
    assert "floors" not in format_folder_info([t, _trace(4)], "f")
    assert t.subset([0, 1, 2]).floor is None


def test_floor_validation():
    assert np.isnan(_trace(3, floor=[0, None, 2]).floor[1])
    with pytest.raises(TraceValidationError, match="3 floors for 6 scans"):
        _trace(floor=[0, 1, 2])
    with pytest.raises(TraceValidationError, match="whole floor numbers"):
        _trace(3, floor=[0, 0.5, 1])
    with pytest.raises(TraceValidationError, match="whole floor numbers"):
        _trace(3, floor=[0, np.inf, 1])
    with pytest.raises(TraceValidationError, match="not numeric"):
        _trace(3, floor=["a", "b", "c"])


def test_info_prints_the_floors(tmp_path):
    t = _trace(floor=[0, 0, np.nan, -2, -2, -2])
    line = "floors:             -2 (3 scans), 0 (2 scans); 1 scan on no known floor"
    assert line in format_info(t)
    text = format_folder_info([t, _trace(4, floor=[0] * 4), _trace(3)], "f")
    assert "floors:" in text and "-2 (1 walk), 0 (2 walks); 1 walk without" in text
