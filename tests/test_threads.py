"""Same seed, same result whatever the BLAS and XLA thread counts: a fit in a fresh process with
one thread and with two writes the same ``latent.csv``, byte for byte."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from wifislam.cli import main


@pytest.fixture(scope="module")
def sim_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("threads") / "sim.csv"
    assert main(["simulate", "--out", str(path), "--quiet"]) == 0
    return path


def _fit(sim_csv, out, threads: int, xla_threads: int) -> bytes:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(threads)
    env["XLA_FLAGS"] = (f"--xla_cpu_multi_thread_eigen={'true' if xla_threads > 1 else 'false'} "
                        f"intra_op_parallelism_threads={xla_threads}")
    env["WIFISLAM_JAX_CACHE"] = "0"
    res = subprocess.run([sys.executable, "-m", "wifislam", "fit", str(sim_csv), "--max-iter",
                          "10", "--quiet", "--out", str(out)], env=env, capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr
    return (out / "latent.csv").read_bytes()


@pytest.mark.slow
def test_the_thread_counts_do_not_change_the_fit(sim_csv, tmp_path):
    one = _fit(sim_csv, tmp_path / "one", 1, 1)
    assert _fit(sim_csv, tmp_path / "two", 2, 2) == one
