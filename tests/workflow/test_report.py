"""Tests of wifislam.workflow.report: a self-contained HTML page from a fake run directory."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from html_tables import Tables as _Tables
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from wifislam.errors import WifiSlamError
from wifislam.workflow.report import render_report, write_report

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
        "arrays": ["latent_mean", "latent_var"],
        "fit": {"objective_history": elbo, "n_iter": 60, "wall_time": 12.34,
                "converged": True, "message": "relative ELBO change < 1e-6"},
    }
    fit = {
        "elbo_history": elbo,
        "iterations": 60,
        "wall_time_s": 12.34,
        "converged": True,
        "data": {"name": train_name, "format": "generic_csv", "scans": 480, "aps": 12,
                 "segments": 1, "duration_s": 960.0, "scan_interval_s": 2.0,
                 "mean_aps_per_scan": 7.25, "rssi_min_dbm": -95.0, "rssi_max_dbm": -31.0,
                 "ground_truth": True, "splits": {}},
        "ate_m": {"rmse": 2.345, "mean": 2.1, "median": 1.9, "p90": 3.8, "reflected": False},
    }
    # as wifislam.workflow.evaluate.evaluate writes it
    evaluation = {"trace": "loop_b.csv", "method": "dglvm", "n_scans": 470, "n_placed": 470,
                  "nn_error_m": {"mean": 3.21, "median": 2.87, "p90": 6.02},
                  "ate_m": {"rmse": 2.9, "mean": 2.6, "median": 2.3, "p90": 4.7,
                            "reflected": False},
                  "ate_metric_m": {"rmse": 2.71, "mean": 2.4, "median": 2.2, "p90": 4.1,
                                   "reflected": False},
                  "map_dims": [0, 1]}
    evaluation_rev = dict(evaluation, trace="loop_a_reversed.csv", n_scans=480, n_placed=480)

    def block(mean, std=0.0, runs=None):
        return {"mean": mean, "std": std, "runs": runs or [mean]}

    # as wifislam.workflow.experiment.run_experiment writes it
    results = {
        "methods": {
            "dglvm": {
                "label": "DGLVM q=10 (paper)", "label_free": True, "deterministic": False,
                "forward": {"nn_error_m": block(3.2, 0.4, [2.8, 3.2, 3.6]),
                            "nn_median_m": block(2.9, 0.3, [2.6, 2.9, 3.2]),
                            "fit_time_s": block(14.0, 1.0, [13.0, 14.0, 15.0]),
                            "ate_train_m": block(2.5, 0.3, [2.2, 2.5, 2.8]),
                            "ate_train_metric_m": block(2.05, 0.1, [1.95, 2.05, 2.15]),
                            "ate_test_m": block(2.75, 0.2, [2.55, 2.75, 2.95]),
                            "corners_train_deg": block(12.4, 2.0, [10.4, 12.4, 14.4]),
                            "corners_train_metric_deg": block(9.6, 1.0, [8.6, 9.6, 10.6])},
                "reverse": {"nn_error_m": block(3.5, 0.5, [3.0, 4.0]),
                            "ate_train_m": block(2.7, 0.2, [2.5, 2.9]),
                            "ate_train_metric_m": block(2.35, 0.1, [2.25, 2.45]),
                            "fit_time_s": block(16.0, 2.0, [14.0, 18.0])},
            },
            # no reverse block, no label, fit time a bare number: tolerated
            "gplvm_wifislam": {"forward": {"nn_error_m": {"mean": 5.1, "std": 0.9},
                                           "ate_train_m": {"mean": 4.0}, "fit_time_s": 3.0}},
            "knn1": {"label": "kNN k=1 (labelled)", "label_free": False,
                     "forward": {"nn_error_m": block(1.1), "fit_time_s": block(0.02)}},
            "isomap": {},
        },
        "settings": {"runs": 3, "seed": 0},
    }
    for name, obj in (("model.json", model), ("fit.json", fit), ("evaluation.json", evaluation),
                      ("evaluation_reverse.json", evaluation_rev), ("results.json", results)):
        (root / name).write_text(json.dumps(obj, indent=2), encoding="utf-8")
    _png(root / "trajectory.png", "line")
    _png(root / "maps" / "signal_map_ap_03.png", "image")
    np.savez(root / "model.npz", **{name: np.arange(4.0) for name in model["arrays"]})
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
    # captions: of the known figures, else from the file names
    assert "Latent trajectory of the training scans" in page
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
    # results.json tables: method x (forward, reverse) mean ± std
    assert "lap 1 \u2192 lap 2 (forward)" in page and "lap 2 \u2192 lap 1 (reverse)" in page
    assert "NN error (m)" in page and "Map ATE, metric (m)" in page
    assert "3.20 \u00b1 0.40" in page
    assert "gplvm_wifislam" in page and "isomap" in page
    # settings + preprocessing, fit
    assert "n_inducing" in page and "missing_dbm" in page
    assert "relative ELBO change &lt; 1e-6" in page
    assert "12.34 s" in page
    assert "<svg" in page  # objective sparkline
    assert "Noise variance released at iteration" not in page  # one-stage fit: no row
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


# ----------------------------------------------------------------------------- reading the tables




def tables(page: str) -> list[list[list[str]]]:
    parser = _Tables()
    parser.feed(page)
    return parser.tables


def table_with(page: str, header: str) -> list[list[str]]:
    """The first table whose header row has a cell ``header``."""
    return next(t for t in tables(page) if t and header in t[0])


def row_of(table, first: str) -> dict[str, str]:
    """The row whose first cell starts with ``first``, as header -> cell."""
    row = next(r for r in table[1:] if r[0].startswith(first))
    return dict(zip(table[0], row))


def kv(page: str) -> dict[str, str]:
    """All two-column key/value rows of the page."""
    return {r[0]: r[1] for t in tables(page) for r in t if len(r) == 2}


# ----------------------------------------------------------------------------- what the writers write


def test_reproduce_tables_read_the_keys_run_experiment_writes(run_dir):
    page = write_report(run_dir).read_text(encoding="utf-8")
    forward, reverse = [t for t in tables(page) if t and "Map ATE, metric (m)" in t[0]]
    dglvm = row_of(forward, "DGLVM q=10 (paper)")
    assert dglvm["Runs"] == "3"
    assert dglvm["NN error (m)"] == "3.20 \u00b1 0.40"
    assert dglvm["NN median (m)"] == "2.90 \u00b1 0.30"
    assert dglvm["Map ATE (m)"] == "2.50 \u00b1 0.30"
    assert dglvm["Map ATE, metric (m)"] == "2.05 \u00b1 0.10"
    assert dglvm["Test ATE (m)"] == "2.75 \u00b1 0.20"
    assert dglvm["Corners (\u00b0)"] == "12 \u00b1 2"
    assert dglvm["Corners, metric (\u00b0)"] == "10 \u00b1 1"
    assert dglvm["Fit time (s)"] == "14.00 \u00b1 1.00"
    rev = row_of(reverse, "DGLVM q=10 (paper)")
    assert rev["Map ATE, metric (m)"] == "2.35 \u00b1 0.10" and rev["Fit time (s)"] == "16.00 \u00b1 2.00"
    # tolerated: no label, a bare number, no reverse block, an empty entry
    gplvm = row_of(forward, "gplvm_wifislam")
    assert gplvm["Map ATE (m)"] == "4.00" and gplvm["Fit time (s)"] == "3.00"
    assert row_of(forward, "isomap")["NN error (m)"] == "\u2014"
    # labelled references have no map: dashes there, numbers where they have them
    knn = row_of(forward, "kNN k=1 (labelled)")
    assert knn["NN error (m)"] == "1.10" and knn["Map ATE (m)"] == "\u2014"
    # bold marks the best label-free method, not the labelled ceiling
    assert '<span class="best">3.20 \u00b1 0.40</span>' in page
    assert '<span class="best">1.10</span>' not in page


def test_evaluation_rows_show_latent_and_metric_ate(run_dir):
    page = write_report(run_dir).read_text(encoding="utf-8")
    ev = table_with(page, "ATE metric RMSE")
    row = row_of(ev, "loop_b.csv")
    assert row["NN mean"] == "3.21" and row["NN p90"] == "6.02"
    assert row["ATE RMSE"] == "2.90" and row["ATE metric RMSE"] == "2.71"
    assert row["ATE metric median"] == "2.20"
    assert row["Latent dims of z1, z2"] == "1, 2"  # 1-based, as the map note names them
    assert len(ev) == 3  # one row per evaluation*.json


def test_splits_fit_scans_walks_and_metric_ate(tmp_path):
    run = make_run_dir(tmp_path / "run")
    fit = json.loads((run / "fit.json").read_text())
    assert "Splits" not in kv(write_report(run).read_text(encoding="utf-8"))  # {}: no row
    fit["data"]["splits"] = {"train": 215, "test": 179}
    fit["fit_scans"] = "lap 1 of uw-floor: 215 of 394 scans"
    fit["ate_metric_m"] = {"rmse": 1.876, "mean": 1.7, "median": 1.6, "p90": 3.1,
                           "reflected": True}
    (run / "fit.json").write_text(json.dumps(fit))
    page = write_report(run).read_text(encoding="utf-8")
    pairs = kv(page)
    assert pairs["Splits"] == "train 215, test 179"
    assert pairs["Fitted on"] == "lap 1 of uw-floor: 215 of 394 scans"
    assert "Splits {}" not in page and "{}" not in pairs.values()
    ate = table_with(page, "Mirrored")
    assert row_of(ate, "latent map")["RMSE"] == "2.35"  # 2.345
    assert row_of(ate, "metric map") == {"Map": "metric map", "RMSE": "1.88", "Mean": "1.70",
                                         "Median": "1.60", "p90": "3.10", "Mirrored": "yes"}


def test_title_names_the_folder_and_the_walks(tmp_path):
    run = make_run_dir(tmp_path / "run", train_name="+".join(f"{i:024x}" for i in range(26)))
    fit = json.loads((run / "fit.json").read_text())
    folder = "/data/ilc2_site2_F4/wifi_waypoint_only"
    fit["data"].update(segments=26, name=fit["data"]["name"],
                       source=";".join(f"{folder}/{i:024x}.txt" for i in range(26)))
    (run / "fit.json").write_text(json.dumps(fit))
    page = write_report(run).read_text(encoding="utf-8")
    assert "<title>wifislam report \u2014 wifi_waypoint_only, 26 walks (dglvm)</title>" in page
    pairs = kv(page)
    assert pairs["Trace"] == "wifi_waypoint_only, 26 walks"
    assert pairs["Walks"] == "26"
    assert pairs["Source"] == f"26 files in {folder}"
    assert "0" * 23 + "1+" not in page  # not the walks' ids joined
    # fit.json "walks" and the input folder, as `wifislam fit DIR` records them
    fit["walks"] = [f"walk{i:02d}" for i in range(26)]
    fit["input_files"] = ["/elsewhere/my_walks"]
    (run / "fit.json").write_text(json.dumps(fit))
    page = write_report(run).read_text(encoding="utf-8")
    assert "<title>wifislam report \u2014 my_walks, 26 walks (dglvm)</title>" in page
    assert "walk00, walk01" in kv(page)["Walks (26)"]


def test_figure_captions_and_one_elbo_plot(run_dir):
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert "<svg" in page  # no elbo.png: the inline sparkline stands in
    _png(run_dir / "elbo.png")
    _png(run_dir / "fig3_trajectories.png")
    _png(run_dir / "maps" / "map_00-11-22-33-44-03.png", "image")
    page = write_report(run_dir).read_text(encoding="utf-8")
    assert "<svg" not in page  # elbo.png is the one ELBO plot
    captions = re.findall(r"<figcaption>([^<]*)<", page)
    assert "ELBO per iteration " in captions
    assert any(c.startswith("Latent trajectory of the training scans") for c in captions)
    assert any(c.startswith("Fig. 3: each method&#x27;s map of lap 1") for c in captions)
    assert any(c.startswith("Signal map of AP 00:11:22:33:44:03") for c in captions)
    # known figures first, in the order the commands write them
    assert page.index("trajectory.png</span>") < page.index("elbo.png</span>") \
        < page.index("fig3_trajectories.png</span>")


def test_localization_figure_in_the_metrics(run_dir):
    _png(run_dir / "localization.png")
    page = write_report(run_dir).read_text(encoding="utf-8")
    metrics = page[page.index('<section id="metrics">'):page.index('<section id="figures">')]
    figures = page[page.index('<section id="figures">'):page.index('<section id="settings">')]
    assert "localization.png</span>" in metrics and "localization.png" not in figures
    assert "Localized test scans against ground truth, and their error CDF" in metrics
    assert "Localized scans against ground truth, and their error CDF" in metrics
    assert len(_images(page)) == 3


@pytest.mark.parametrize("damage", ["truncate", "garbage", "npy", "missing_array"])
def test_corrupt_model_npz_fails_naming_the_file(run_dir, damage):
    npz = run_dir / "model.npz"
    data = npz.read_bytes()
    if damage == "truncate":
        npz.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        npz.write_bytes(b"\x00not a zip file\x00" * 10)
    elif damage == "npy":  # one array (.npy), not an archive
        with open(npz, "wb") as fh:
            np.save(fh, np.arange(3.0))
    else:
        np.savez(npz, latent_mean=np.arange(3.0))  # latent_var (named in model.json) missing
    (run_dir / "report.html").unlink(missing_ok=True)
    with pytest.raises(WifiSlamError, match=r"model\.npz"):
        write_report(run_dir)
    assert not (run_dir / "report.html").exists()


def test_corrupt_member_of_model_npz_fails(run_dir):
    npz = run_dir / "model.npz"
    data = bytearray(npz.read_bytes())
    at = data.index(b"\x93NUMPY") + 140  # inside the first array's data
    data[at] ^= 0xFF
    npz.write_bytes(bytes(data))
    with pytest.raises(WifiSlamError, match=r"model\.npz.*checksum"):
        write_report(run_dir)


def test_reproduce_folder_without_model_json(tmp_path):
    run = make_run_dir(tmp_path / "rep")
    for name in ("model.json", "model.npz", "fit.json", "evaluation.json",
                 "evaluation_reverse.json"):
        (run / name).unlink()
    res = json.loads((run / "results.json").read_text())
    res["data"] = {"name": "uw-floor", "scans": 394, "aps": 30, "segments": 1,
                   "splits": {"train": 215, "test": 179}, "train_scans": 215, "test_scans": 179}
    (run / "results.json").write_text(json.dumps(res))
    page = write_report(run).read_text(encoding="utf-8")
    assert "<title>wifislam report \u2014 uw-floor (reproduce, 4 methods)</title>" in page
    assert kv(page)["Splits"] == "train 215, test 179"
    assert "<h2>Settings</h2>" not in page and "<h2>Fit</h2>" not in page
    assert "No evaluation" not in page and "model.npz" not in page


def test_fit_section_names_the_noise_release(run_dir):
    model = json.loads((run_dir / "model.json").read_text())
    model["fit"]["noise_release"] = 17  # as LatentModel._save_state records it
    (run_dir / "model.json").write_text(json.dumps(model))
    fit = json.loads((run_dir / "fit.json").read_text())
    fit.update(noise_release_iteration=17, relative_change_last_50=0.0123, max_iter=60,
               latent_columns={"z1": "latent dim 2", "z2": "latent dim 1"})
    (run_dir / "fit.json").write_text(json.dumps(fit))
    pairs = kv(write_report(run_dir).read_text(encoding="utf-8"))
    assert pairs["Noise variance released at iteration"] == "17"
    assert pairs["Iteration limit"] == "60"
    assert pairs["Map axes"] == "z1 = latent dim 2, z2 = latent dim 1"
    last = model["fit"]["objective_history"][-1]
    assert pairs["Final ELBO (nats)"] == f"{last:,.1f}".replace(",", " ")  # thin space read as " "
