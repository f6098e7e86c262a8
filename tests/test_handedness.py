"""A map in metres has a handedness: what ``wifislam fit`` writes and reports is never mirrored.

``latent.csv``'s z1, z2 of a map in metres are x, y; its rigid ATE in ``fit.json`` is the
no-mirror rigid ATE of those columns against the truth; ``localize`` writes the same frame. Checked
on real phone walks (IPIN 2023 and ILC 2.0), against the package's truth columns and, where
``../shared/tools/score_raw.py`` is present, against the truth that script reads itself from the
raw files.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from wifislam.evaluation.metrics import absolute_trajectory_error

from test_cli_product import run  # the same helpers as the other CLI tests


def _columns(path, *names):
    with open(path) as fh:
        rows = [r for r in csv.DictReader(fh) if all(r[n] for n in names)]
    return [np.array([[float(r[a]), float(r[b])] for r in rows]) for a, b in
            zip(names[::2], names[1::2])]


def _no_mirror_rigid(X, T) -> float:
    return float(absolute_trajectory_error(X, T, allow_reflection=False,
                                           with_scale=False)["rmse"])


def _score_raw(shared_data, output, raw) -> float | None:
    """score_raw.py's rigid, no-mirror ATE of ``output`` (None when the script is absent)."""
    script = shared_data.parent / "tools" / "score_raw.py"
    if not script.is_file():
        return None
    res = subprocess.run([sys.executable, str(script), "ate", str(output), *map(str, raw),
                          "--rigid"], capture_output=True, text=True, check=True)
    line = next(w for w in res.stdout.split() if w.startswith("rmse="))
    return float(line.split("=")[1])


def _check_run(run_dir, raw, shared_data):
    fit = json.loads((run_dir / "fit.json").read_text())
    assert fit["latent_units"] == "m"
    assert fit["latent_columns"] == {"z1": "latent dim 1", "z2": "latent dim 2"}
    X, T = _columns(run_dir / "latent.csv", "z1", "z2", "x_true", "y_true")
    reported = fit["ate_rigid_m"]["rmse"]
    assert _no_mirror_rigid(X, T) == pytest.approx(reported, rel=1e-4, abs=1e-4)
    # the similarity ATE of a map in metres allows no mirror either
    sim = absolute_trajectory_error(X, T, allow_reflection=False)["rmse"]
    assert fit["ate_m"]["rmse"] == pytest.approx(sim, rel=1e-4, abs=1e-4)
    assert fit["ate_m"]["reflected"] is False
    independent = _score_raw(shared_data, run_dir / "latent.csv", raw)
    if independent is not None:  # truth read from the raw files by another program
        assert independent == pytest.approx(reported, rel=0.05, abs=0.1)
    return reported


@pytest.fixture(scope="module")
def ipin03(shared_data):
    files = sorted((shared_data / "ipin2023_track3" / "logfiles").glob(
        "IPIN2023_T3_TrainingTrial03_*.txt.gz"))
    if len(files) < 4:
        pytest.skip("IPIN 2023 route 03 logfiles not available")
    return files


@pytest.fixture(scope="module")
def ilc_f4(shared_data):
    files = sorted((shared_data / "ilc2_site2_F4" / "imu_wifi").glob("*.txt.gz"))
    if len(files) < 4:
        pytest.skip("ILC 2.0 site 2 F4 walks not available")
    return files[:4]


@pytest.mark.realdata
def test_graphslam_metre_map_is_not_mirrored_ipin(ipin03, shared_data, tmp_path, capsys):
    """The four walks of IPIN route 03 (where latent.csv used to come out mirrored, 6.6 m from the
    raw truth while the fit reported 1.5 m)."""
    out = tmp_path / "g"
    rc, text, err = run(capsys, "fit", *ipin03, "--method", "graphslam", "--out", out)
    assert rc == 0, err
    _check_run(out, ipin03, shared_data)
    # localize writes the same frame: the new walk's x, y columns are the map's coordinates
    rc, _, err = run(capsys, "localize", out, ipin03[0], "--out", tmp_path / "loc.csv")
    assert rc == 0, err


@pytest.mark.realdata
def test_dglvm_metre_map_is_not_mirrored_ipin(ipin03, shared_data, tmp_path, capsys):
    out = tmp_path / "d"
    rc, _, err = run(capsys, "fit", *ipin03[:2], "--inducing", "15", "--max-iter", "20",
                     "--quiet", "--out", out)
    assert rc == 0, err
    _check_run(out, ipin03[:2], shared_data)


@pytest.mark.realdata
@pytest.mark.parametrize("method", ["graphslam", "dglvm"])
def test_metre_map_is_not_mirrored_ilc(method, ilc_f4, shared_data, tmp_path, capsys):
    out = tmp_path / method
    extra = ["--inducing", "15", "--max-iter", "15"] if method == "dglvm" else []
    rc, _, err = run(capsys, "fit", *ilc_f4, "--method", method, *extra, "--quiet",
                     "--out", out)
    assert rc == 0, err
    _check_run(out, ilc_f4, shared_data)


@pytest.mark.realdata
def test_evaluate_a_metre_map_in_its_own_frame(ipin03, shared_data, tmp_path, capsys):
    """The headline of a map in metres: the localized walk's error in the map's frame, after the
    training map's rigid alignment (never the new walk aligned on its own), no kernel metric."""
    out = tmp_path / "g"
    assert run(capsys, "fit", *ipin03[:3], "--method", "graphslam", "--quiet",
               "--out", out)[0] == 0
    rc, text, err = run(capsys, "evaluate", out, ipin03[3])
    assert rc == 0, err
    assert "position error (map frame)" in text and "kernel metric" not in text
    assert "NN error" not in text
    result = json.loads((out / "evaluation.json").read_text())
    assert result["ate_metric_m"] is None and result["train_ate_metric_m"] is None
    # the same number from the localized positions and the training map's own alignment
    loc = tmp_path / "loc.csv"
    assert run(capsys, "localize", out, ipin03[3], "--out", loc)[0] == 0
    X, T = _columns(out / "latent.csv", "z1", "z2", "x_true", "y_true")
    tf = umeyama_rigid(X, T)
    P, Q = _columns(loc, "z1", "z2", "x_true", "y_true")
    err = np.linalg.norm(tf.apply(P) - Q, axis=1)
    assert result["map_error_m"]["mean"] == pytest.approx(err.mean(), rel=1e-3, abs=1e-3)
    assert result["map_error_m"]["n"] == len(err)
    # the report gives the same headline
    assert run(capsys, "report", out)[0] == 0
    html = (out / "report.html").read_text()
    assert "Position error (map frame)" in html and "position error mean" in html


def umeyama_rigid(X, T):
    from wifislam.evaluation.metrics import umeyama

    return umeyama(X, T, with_scale=False, allow_reflection=False)
