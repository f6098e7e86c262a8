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
