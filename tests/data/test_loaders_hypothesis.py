"""Property-based robustness of the loaders: whatever the bytes, ``load`` either returns traces or
raises a :class:`~wifislam.errors.WifiSlamError` (never another exception)."""

import gzip
import warnings

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wifislam.data import ScanTrace, load
from wifislam.errors import WifiSlamError

SETTINGS = settings(max_examples=100, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

VALID = {
    "uw.txt": "10.0 aa:00 1.0 2.0 -60\n10.0 bb:00 1.0 2.0 -70\n11.5 aa:00 1.5 2.0 -61\n"
              "13.0 bb:00 2.0 2.0 -72\n13.0 cc:00 2.0 2.0 -80\n14.5 aa:00 2.5 2.0 -65\n",
    "walk.slam": "time,x,y,aa:00,bb:00\n0.0,10.0,20.0,-60.0,-100.0\n0.5,10.5,20.0,-61.0,-100.0\n"
                 "1.0,11.0,20.0,-100.0,-55.0\n1.5,11.5,20.0,-62.0,-56.0\n",
    "ilc.txt": "#\tstartTime:1000000\n1000000\tTYPE_WAYPOINT\t0.0\t0.0\n"
               "1002000\tTYPE_WIFI\t\tbb:01\t-50\t2437\t1001900\n"
               "1002000\tTYPE_WIFI\tcafe\taa:01\t-60\t2437\t1001900\n"
               "1004000\tTYPE_WAYPOINT\t4.0\t8.0\n1004000\tTYPE_WIFI\t\taa:01\t-62\t2437\t1003900\n"
               "1006000\tTYPE_WIFI\t\taa:01\t-63\t2437\t1005900\n"
               "1008000\tTYPE_WIFI\t\tbb:01\t-52\t2437\t1000000\n",
    "long.csv": "time,ap,rssi,x,y\n0.0,ap1,-60,0.0,0.0\n0.0,ap2,-70,0.0,0.0\n1.0,ap1,-61,1.0,0.0\n"
                "2.0,ap2,-72,2.0,0.0\n2.0,ap3,-80,2.0,0.0\n",
    "wide.csv": "time,x,y,ap1,ap2\n0.0,0.0,0.0,-60,\n1.0,1.0,0.0,NaN,-55\n2.0,2.0,0.0,-62,-56\n",
}

#: Pieces of the formats' syntax, so that random text gets past detection and into the parsers.
TOKENS = ["\t", ",", " ", "\n", "\r\n", "\r", "#", "#\t", "TYPE_WIFI", "TYPE_WAYPOINT", "TYPE_X",
          "time", "x", "y", "ap", "rssi", "time,x,y,", "time,ap,rssi", "-100", "-100.0", "-50",
          "0", "1", "1.5", "1e308", "-1e308", "1000", "nan", "NaN", "inf", "-inf", "aa:bb", '"',
          "\ufeff", "é", "\x00", "", "1_0"]


def outcome_ok(path, **options):
    """Load ``path``; fail on anything but traces or a WifiSlamError."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = load(path, **options)
        except WifiSlamError:
            return
    traces = result if isinstance(result, list) else [result]
    assert traces and all(isinstance(t, ScanTrace) for t in traces)
    for t in traces:
        assert t.n_scans >= 3 and t.n_aps >= 1


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@SETTINGS
@given(data=st.binary(max_size=2000), gz=st.booleans())
def test_random_bytes(work, data, gz):
    path = work / "random.bin"
    path.write_bytes(gzip.compress(data) if gz else data)
    outcome_ok(path)


@SETTINGS
@given(text=st.text(max_size=500))
def test_random_text(work, text):
    path = work / "random.txt"
    path.write_bytes(text.encode("utf-8", errors="surrogatepass"))
    outcome_ok(path)


@SETTINGS
@given(tokens=st.lists(st.sampled_from(TOKENS), max_size=80),
       fmt=st.sampled_from([None, "uw-floor", "slam", "ilc2", "csv", "csv-long", "csv-wide"]))
def test_format_like_text(work, tokens, fmt):
    path = work / "tokens.txt"
    path.write_bytes("".join(tokens).encode("utf-8", errors="surrogatepass"))
    outcome_ok(path, format=fmt)


@SETTINGS
@given(name=st.sampled_from(sorted(VALID)), cut=st.floats(0, 1), gz=st.booleans())
def test_truncated_valid_files(work, name, cut, gz):
    data = VALID[name].encode()
    data = data[: int(cut * len(data))]
    path = work / ("trunc-" + name)
    path.write_bytes(gzip.compress(data) if gz else data)
    outcome_ok(path)


@SETTINGS
@given(name=st.sampled_from(sorted(VALID)), cut=st.floats(0, 1))
def test_truncated_gzip_streams(work, name, cut):
    data = gzip.compress(VALID[name].encode())
    path = work / "cut.gz"
    path.write_bytes(data[: int(cut * len(data))])
    outcome_ok(path)


@SETTINGS
@given(name=st.sampled_from(sorted(VALID)), edits=st.lists(
    st.tuples(st.floats(0, 1), st.sampled_from(TOKENS)), min_size=1, max_size=5))
def test_edited_valid_files(work, name, edits):
    text = VALID[name]
    for where, token in edits:
        k = int(where * len(text))
        text = text[:k] + token + text[k + 1:]
    path = work / ("edit-" + name)
    path.write_bytes(text.encode("utf-8", errors="surrogatepass"))
    outcome_ok(path)


@SETTINGS
@given(max_age=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)))
def test_ilc_max_age_any_value(work, max_age):
    path = work / "age-ilc.txt"
    path.write_text(VALID["ilc.txt"])
    outcome_ok(path, max_age_s=max_age)


@pytest.fixture(scope="module")
def uw_head(shared_data):
    lines = (shared_data / "uw_robot_wireless" / "uw-floor.txt").read_bytes().split(b"\n")
    return b"\n".join(lines[:300])


@pytest.mark.realdata
@SETTINGS
@given(cut=st.floats(0, 1))
def test_truncated_real_uw_floor(work, uw_head, cut):
    path = work / "uw-head.txt"
    path.write_bytes(uw_head[: int(cut * len(uw_head))])
    outcome_ok(path)
