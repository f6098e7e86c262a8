"""The two-thread split of elementwise work (wifislam._parts): every row once, the same bits."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from wifislam._parts import PARTS, in_parts, one_thread
from wifislam.walks.similarity import weighted_jaccard


def test_every_row_once_in_order():
    seen = np.zeros(1001, dtype=int)

    def rows(r):
        seen[r] += 1

    in_parts(rows, seen.size)
    assert (seen == 1).all()
    calls = []
    in_parts(calls.append, 10, split=False)
    assert calls == [slice(0, 10)]
    calls.clear()
    in_parts(calls.append, 10)
    assert len(calls) == PARTS and calls[0].start == 0 and calls[-1].stop == 10
    calls.clear()
    with one_thread():  # fit-many's workers: one core each
        in_parts(calls.append, 10)
    assert calls == [slice(0, 10)]
    calls.clear()
    in_parts(calls.append, 10)
    assert len(calls) == PARTS


def test_an_error_in_a_part_is_raised():
    def rows(r):
        if r.start > 0:
            raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        in_parts(rows, 100)


def test_split_similarity_is_bit_identical():
    rng = np.random.default_rng(0)
    A = np.where(rng.random((300, 400)) < 0.3, rng.random((300, 400)) * 50.0, 0.0)
    B = A[::2]
    tot = A.sum(1)[:, None] + B.sum(1)[None, :]
    l1 = cdist(A, B, "cityblock")
    direct = np.where(tot > 0, np.clip((tot - l1) / (tot + l1), 0.0, 1.0), 0.0)
    assert A.shape[0] * B.shape[0] * A.shape[1] >= 1e7  # the split path
    assert np.array_equal(weighted_jaccard(A, B), direct)


def _one_and_two(monkeypatch, compute):
    """``compute()`` with the work in one thread and split over two."""
    import wifislam._parts as parts

    out = []
    for k in (1, 2):
        monkeypatch.setattr(parts, "PARTS", k)
        out.append(compute())
    return out


def test_split_path_loss_residuals_and_jacobian_are_bit_identical(monkeypatch):
    from wifislam.walks import path_loss

    rng = np.random.default_rng(1)
    n, p = 400, 120
    seg = np.repeat(np.arange(8), n // 8)
    X0 = rng.normal(size=(n, 2)) * 20.0
    R = rng.uniform(-90, -40, size=(n, p))
    R[rng.uniform(size=(n, p)) < 0.45] = np.nan
    prob = path_loss._Problem(R, X0, seg, 0, 3.0, 2.0, 1.0, 5.0, 0.2, 50.0,
                              np.nonzero(np.isnan(R)))
    assert prob.hi.size + prob.mi.size >= path_loss._SPLIT_ROWS  # the split path
    z = np.concatenate([rng.normal(size=8) * 0.1, (prob.c0 + rng.normal(size=(8, 2))).ravel(),
                        rng.normal(size=2 * p) * 10, rng.uniform(-40, -20, p),
                        rng.uniform(2, 4, p), rng.normal(size=8) * 4])

    def compute():
        prob._last = None
        return prob.residuals(z), prob.jacobian(z)

    (r1, J1), (r2, J2) = _one_and_two(monkeypatch, compute)
    assert np.array_equal(r1, r2)
    assert np.array_equal(J1.data, J2.data) and np.array_equal(J1.indices, J2.indices)


def test_split_pair_votes_are_bit_identical(monkeypatch):
    from wifislam.walks.pairs import pair_poses

    rng = np.random.default_rng(2)
    W, per = 14, 12  # 91 pairs of walks: the split path
    seg = np.repeat(np.arange(W), per)
    tracks = np.cumsum(rng.normal(size=(W * per, 2)), axis=0)
    rssi = rng.uniform(-90, -40, size=(W * per, 40))
    rssi[rng.uniform(size=rssi.shape) < 0.5] = np.nan
    a, b = _one_and_two(monkeypatch, lambda: pair_poses(rssi, tracks, seg))
    assert a["a"].size >= 64
    assert all(np.array_equal(a[k], b[k]) for k in a)
