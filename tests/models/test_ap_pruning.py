"""AP pruning before a fit: ``min_ap_scans`` drops the APs heard in fewer training scans,
the model records how many (``n_aps_dropped_``) and says so in a warning (the CLI prints warnings
as ``warning: ...`` lines); dropping the never-heard APs of the default ``min_ap_scans=1`` is
silent."""

import warnings

import numpy as np
import pytest

from wifislam.data.trace import ScanTrace
from wifislam.models.isomap import IsomapSLAM as Isomap


def _trace():
    """40 scans of 10 APs: AP j (j < 6) heard in every scan, AP 6 in 1 scan, AP 7 in 3, AP 8 in
    4, AP 9 never."""
    rng = np.random.default_rng(0)
    n = 40
    rssi = rng.uniform(-80, -40, size=(n, 10))
    for j, heard in ((6, 1), (7, 3), (8, 4), (9, 0)):
        rssi[heard:, j] = np.nan
    return ScanTrace(rssi=rssi, times=np.arange(n, dtype=float), ap_ids=tuple(f"ap{j}" for j in range(10)))


@pytest.mark.parametrize("k,dropped", [(2, 2), (4, 3), (5, 4)])
def test_min_ap_scans_drops_rare_aps_and_says_how_many(k, dropped):
    model = Isomap(n_neighbors=5, min_ap_scans=k)
    with pytest.warns(UserWarning, match=rf"dropped {dropped} of 10 APs heard in fewer than {k} "):
        model.fit(_trace())
    assert model.n_aps_dropped_ == dropped
    assert len(model.ap_ids_) == 10 - dropped
    kept_rare = {"ap6": k <= 1, "ap7": k <= 3, "ap8": k <= 4}
    assert {a: a in model.ap_ids_ for a in kept_rare} == kept_rare


def test_default_drops_never_heard_aps_silently():
    model = Isomap(n_neighbors=5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.fit(_trace())
    assert model.n_aps_dropped_ == 1 and "ap9" not in model.ap_ids_


def test_thousands_separator_in_the_message():
    rng = np.random.default_rng(1)
    n, p = 30, 1500
    rssi = np.full((n, p), np.nan)
    rssi[:, :20] = rng.uniform(-80, -40, size=(n, 20))
    rssi[0, 20:] = -85.0  # 1,480 APs heard once
    trace = ScanTrace(rssi=rssi, times=np.arange(n, dtype=float), ap_ids=tuple(f"a{j}" for j in range(p)))
    with pytest.warns(UserWarning, match="dropped 1,480 of 1,500 APs heard in fewer than 2 "):
        Isomap(n_neighbors=5, min_ap_scans=2).fit(trace)
