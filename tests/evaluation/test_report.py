"""Tests of wifislam.evaluation.report: a self-contained HTML page from a fake run directory."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from wifislam.errors import WifiSlamError
from wifislam.evaluation.report import render_report, write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
EVIL = "<script>alert('x')</script>"


def _png(path: Path, kind: str = "line") -> Path:
    fig = Figure(figsize=(3, 2.4), dpi=50)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    t = np.linspace(0, 2 * np.pi, 50)
    if kind == "line":
        ax.plot(np.cos(t), np.sin(t), "k-")
        ax.set_aspect("equal")
    else:
        ax.imshow(np.outer(np.sin(t), np.cos(t)), cmap="viridis")
    ax.set_title(path.stem)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def make_run_dir(root: Path, train_name: str = "loop_a.csv") -> Path:
    """A run directory with every piece the report reads (small, synthetic values)."""
    root.mkdir(parents=True, exist_ok=True)
    elbo = list(-5000.0 + 4000.0 * (1 - np.exp(-np.arange(60) / 12.0)))
    model = {
        "format": "wifislam-model",
        "schema_version": 1,
        "wifislam_version": "0.1.0",
        "method": "dglvm",
        "settings": {"n_inducing": 50, "dynamics": True, "diversity_weight": 0.5,
                     "kernel": {"name": "rbf", "lengthscale": 1.5}},
        "ap_ids": [f"00:11:22:33:44:{i:02x}" for i in range(12)],
        "preprocessing": {"missing_dbm": -100.0, "min_ap_count": 5, "standardize": True},
        "train_name": train_name,
        "fit": {"objective_history": elbo, "n_iter": 60, "wall_time": 12.34,
                "converged": True, "message": "relative ELBO change < 1e-6"},
    }
    fit = {
        "elbo_history": elbo,
        "iterations": 60,
        "wall_time_s": 12.34,
        "converged": True,
        "data": {"name": train_name, "format": "generic_csv", "scans": 480, "aps": 12,
                 "duration_s": 960.0, "scan_interval_s": 2.0, "mean_aps_per_scan": 7.25,
                 "rssi_min_dbm": -95.0, "rssi_max_dbm": -31.0, "ground_truth": True},
        "ate_m": {"rmse": 2.345, "mean": 2.1, "median": 1.9, "p90": 3.8},
    }
    evaluation = {"trace": "loop_b.csv", "n_scans": 470,
                  "nn_error_m": {"mean": 3.21, "median": 2.87, "p90": 6.02},
                  "ate_m": {"rmse": 2.9, "mean": 2.6, "median": 2.3, "p90": 4.7},
                  "map_dims": [0, 1]}
    evaluation_rev = dict(evaluation, trace="loop_a_reversed.csv", n_scans=480)
    results = {
        "methods": {
            "dglvm": {"forward": {"nn_error_m": {"mean": 3.2, "std": 0.4, "runs": [2.8, 3.2, 3.6]},
                                  "ate_m": {"mean": 2.5, "std": 0.3, "runs": [2.2, 2.5, 2.8]}},
                      "reverse": {"nn_error_m": {"mean": 3.5, "std": 0.5, "runs": [3.0, 4.0]},
                                  "ate_m": {"mean": 2.7, "std": 0.2}},
                      "fit_time_s": {"mean": 14.0, "std": 1.0}},
            "gplvm_wifislam": {"forward": {"nn_error_m": {"mean": 5.1, "std": 0.9},
                                           "ate_m": {"mean": 4.0}},
                               # no reverse block, fit time a bare number: tolerated
                               "fit_time_s": 3.0},
            "isomap": {},
        },
        "settings": {"runs": 3, "seed": 0},
    }
    for name, obj in (("model.json", model), ("fit.json", fit), ("evaluation.json", evaluation),
                      ("evaluation_reverse.json", evaluation_rev), ("results.json", results)):
        (root / name).write_text(json.dumps(obj, indent=2), encoding="utf-8")
    _png(root / "trajectory.png", "line")
    _png(root / "maps" / "signal_map_ap_03.png", "image")
    return root


@pytest.fixture
def run_dir(tmp_path) -> Path:
    return make_run_dir(tmp_path / "run")


def _images(page: str) -> list[bytes]:
    return [base64.b64decode(m) for m in
            re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)]


def test_writes_report_html(run_dir):
    out = write_report(run_dir)
    assert out == run_dir / "report.html"
    page = out.read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>")
    assert page.rstrip().endswith("</html>")
    assert "<title>wifislam report \u2014 loop_a.csv (dglvm)</title>" in page
    assert not list(run_dir.glob(".report.html.*"))  # atomic write left no temporary file


def test_images_embedded(run_dir):
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert "data:image/png;base64" in page
    imgs = _images(page)
    assert len(imgs) == 2
    assert all(b.startswith(PNG_MAGIC) for b in imgs)
    assert imgs[0] == (run_dir / "trajectory.png").read_bytes()
    assert imgs[1] == (run_dir / "maps" / "signal_map_ap_03.png").read_bytes()
    # captions from the file names
    assert "Trajectory" in page
    assert "Signal map ap 03" in page


def test_self_contained(run_dir):
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert "http://" not in page and "https://" not in page
    assert "<script" not in page.lower()
    assert "<link" not in page.lower()
    assert "@import" not in page and "url(" not in page
    # every src= is an embedded data URI
    for src in re.findall(r'\bsrc="([^"]*)"', page):
        assert src.startswith("data:image/png;base64,")


def test_strings_escaped(tmp_path):
    run = make_run_dir(tmp_path / "evil", train_name=EVIL)
    model = json.loads((run / "model.json").read_text())
    model["settings"]["note"] = "<b>bold</b> & more"
    model["fit"]["message"] = '"quoted" <i>'
    (run / "model.json").write_text(json.dumps(model))
    res = json.loads((run / "results.json").read_text())
    res["methods"]["<img src=x onerror=alert(1)>"] = {}
    (run / "results.json").write_text(json.dumps(res))
    page = write_report(run).read_text(encoding="utf-8")
    assert EVIL not in page
    assert "<script" not in page.lower()
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in page
    assert "&lt;b&gt;bold&lt;/b&gt; &amp; more" in page
    assert "&quot;quoted&quot; &lt;i&gt;" in page
    assert "<img src=x" not in page
    assert "&lt;img src=x onerror=alert(1)&gt;" in page


def test_sections_and_tables(run_dir):
    page = write_report(run_dir).read_text(encoding="utf-8")
    for section in ("Data", "Metrics", "Figures", "Settings", "Fit"):
        assert f"<h2>{section}</h2>" in page
    assert page.count("<table") >= 6
    # data summary
    assert "Access points" in page and "480" in page and "generic_csv" in page
    # evaluation rows, one per evaluation*.json
    assert "loop_b.csv" in page and "loop_a_reversed.csv" in page
    assert "3.21" in page and "6.02" in page
    # results.json table: method x forward/reverse mean ± std
    assert "Forward NN (m)" in page and "Reverse ATE (m)" in page
    assert "3.20 \u00b1 0.40" in page
    assert "gplvm_wifislam" in page and "isomap" in page
    # settings + preprocessing, fit
    assert "n_inducing" in page and "missing_dbm" in page
    assert "relative ELBO change &lt; 1e-6" in page
    assert "12.34 s" in page
    assert "<svg" in page  # objective sparkline
    assert "wifislam 0.1.0" in page


def test_only_model_json(tmp_path):
    run = tmp_path / "bare"
    run.mkdir()
    (run / "model.json").write_text(json.dumps({"method": "isomap"}))
    page = write_report(run).read_text(encoding="utf-8")
    assert "wifislam report \u2014 bare (isomap)" in page
    assert "No evaluation" in page
    assert "No figures" in page
    assert "fit.json not found" in page
    assert "data:image/png" not in page


def test_corrupt_optional_file_is_noted(run_dir):
    (run_dir / "results.json").write_text("{not json")
    (run_dir / "maps" / "fake.png").write_text("not a png")
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert "results.json could not be read" in page
    assert "not a PNG file" in page
    assert len(_images(page)) == 2


def test_screenshot_of_report_not_embedded(run_dir):
    _png(run_dir / "report.png")
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert len(_images(page)) == 2


def test_error_without_model_json(tmp_path):
    (tmp_path / "fit.json").write_text("{}")
    with pytest.raises(WifiSlamError, match="model.json"):
        write_report(tmp_path)
    assert not (tmp_path / "report.html").exists()
    with pytest.raises(WifiSlamError, match="not a directory"):
        render_report(tmp_path / "missing")


def test_error_on_corrupt_model_json(tmp_path):
    (tmp_path / "model.json").write_text("[1, 2")
    with pytest.raises(WifiSlamError, match="model.json"):
        write_report(tmp_path)
