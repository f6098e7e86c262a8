"""The report on real output: the writers run (reproduce, demo), then every number they wrote
must appear in report.html, and no cell that has a number shows a dash."""

from __future__ import annotations

import json

import pytest

from html_tables import Tables as _Tables

from wifislam.workflow.report import RESULT_COLUMNS, write_report

DASH = "\u2014"


def tables(page: str):
    parser = _Tables()
    parser.feed(page)
    return parser.tables


def rows_by_first_cell(table) -> dict[str, dict[str, str]]:
    return {row[0]: dict(zip(table[0], row)) for row in table[1:]}


def shown(block, digits: int) -> str:
    """How the report shows a results.json block: mean, and ± std when the runs differ."""
    text = f"{block['mean']:.{digits}f}"
    return text + (f" \u00b1 {block['std']:.{digits}f}" if block["std"] > 0 else "")


@pytest.mark.slow
def test_report_of_a_reproduce_run(tmp_path):
    from wifislam.workflow.experiment import run_experiment

    out = tmp_path / "reproduce"
    # what `wifislam reproduce --simulated --quick --runs 1 --methods isomap knn1` runs, in this
    # process (no worker processes to start): the two cheapest methods, one label-free
    run_experiment(simulated=True, quick=True, runs=1, methods=["isomap", "knn1"], out=out,
                   workers=1, verbose=False)
    results = json.loads((out / "results.json").read_text(encoding="utf-8"))
    page = write_report(out).read_text(encoding="utf-8")

    directions = [t for t in tables(page) if t and t[0][:2] == ["Method", "Runs"]]
    assert len(directions) == 2  # forward, reverse
    for table, direction in zip(directions, ("forward", "reverse")):
        rows = rows_by_first_cell(table)
        for key, entry in results["methods"].items():
            row = next(r for first, r in rows.items() if first.startswith(entry["label"]))
            for col in RESULT_COLUMNS:
                block = entry[direction].get(col.key)
                if block is None:  # e.g. a labelled method has no map: a dash
                    assert row[col.label] == DASH, (key, col.key)
                else:
                    assert row[col.label] == shown(block, col.digits), (key, direction, col.key)
    isomap = next(r for first, r in rows_by_first_cell(directions[0]).items()
                  if first.startswith("Isomap"))
    assert DASH not in isomap.values()  # a label-free method has every column
    data = {r[0]: r[1] for t in tables(page) for r in t if len(r) == 2}
    split = results["data"]["splits"]
    assert data["Splits"] == f"train {split['train']}, test {split['test']}"
    for name in ("fig3_trajectories.png", "fig4_errors.png", "fig_error_cdf.png"):
        assert f"{name}</span></figcaption>" in page
    assert "Fig. 3: each method" in page and "Fig. 4: mean localization error" in page


@pytest.mark.slow
def test_report_of_a_demo_run(tmp_path, capsys):
    from wifislam.cli import main

    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--max-iter", "30", "--quiet"]) == 0
    evaluation = json.loads((out / "evaluation.json").read_text(encoding="utf-8"))
    fit = json.loads((out / "fit.json").read_text(encoding="utf-8"))
    page = write_report(out).read_text(encoding="utf-8")
    all_tables = tables(page)

    ev_table = next(t for t in all_tables if t and "ATE metric RMSE" in t[0])
    row = dict(zip(ev_table[0], ev_table[1]))
    assert row["Trace"] == evaluation["trace"]
    assert row["NN mean"] == f"{evaluation['nn_error_m']['mean']:.2f}"
    assert row["NN median"] == f"{evaluation['nn_error_m']['median']:.2f}"
    assert row["NN p90"] == f"{evaluation['nn_error_m']['p90']:.2f}"
    assert row["ATE RMSE"] == f"{evaluation['ate_m']['rmse']:.2f}"
    assert row["ATE metric RMSE"] == f"{evaluation['ate_metric_m']['rmse']:.2f}"
    assert DASH not in row.values()

    ate = rows_by_first_cell(next(t for t in all_tables if t and "Mirrored" in t[0]))
    assert ate["latent map"]["RMSE"] == f"{fit['ate_m']['rmse']:.2f}"
    if fit.get("ate_metric_m"):
        assert ate["metric map"]["RMSE"] == f"{fit['ate_metric_m']['rmse']:.2f}"
    data = {r[0]: r[1] for t in all_tables for r in t if len(r) == 2}
    assert data["Scans"] == str(fit["data"]["scans"])
    assert "Splits" not in data or "{" not in data["Splits"]
    if "fit_scans" in fit:
        assert data["Fitted on"] == fit["fit_scans"]
    assert data["Iterations"] == str(fit["iterations"])

    assert "elbo.png</span></figcaption>" in page and "<svg" not in page  # one ELBO plot
    if (out / "localization.png").exists():
        metrics = page[page.index('<section id="metrics">'):page.index('<section id="figures">')]
        assert "localization.png</span></figcaption>" in metrics
    assert "Signal map of AP " in page
