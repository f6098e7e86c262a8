"""Shared test setup: single-threaded numerics and the location of the real data."""

import json
import os
from pathlib import Path

import pytest

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

#: ``../shared/data`` relative to the repository root (this file is ``<root>/tests/conftest.py``):
#: public data the project may read but not redistribute (see the README.md there).
SHARED_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` next to the repository; skips the test when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not available: {SHARED_DATA.resolve()} does not exist")
    return SHARED_DATA


@pytest.fixture(scope="session")
def bgplvm_reference(shared_data):
    """(arrays, metadata) of ``../shared/reference/bgplvm_fixture.npz/.json``; skips when absent."""
    ref = shared_data.parent / "reference"
    npz, js = ref / "bgplvm_fixture.npz", ref / "bgplvm_fixture.json"
    if not (npz.is_file() and js.is_file()):
        pytest.skip(f"reference fixture not available in {ref}")
    import numpy as np  # here, not at the top: the thread settings above come first

    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, json.loads(js.read_text())
