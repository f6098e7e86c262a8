"""Every kind of run folder reads right in its report: a phone run (a map in metres, with its
inertial streams and anchors), the phone experiment of ``reproduce``, a UW run's summary, and
fit-many's index page."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from test_report import _png, kv, make_run_dir, row_of, table_with, tables

from wifislam.data.trace import ScanTrace
from wifislam.workflow.fit_many import FloorResult, write_summary
from wifislam.workflow.records import FitSummary
from wifislam.workflow.report import write_report

EVIL = "<em>x"  # no "/": it names a figure file too


def _ate(rmse):
    return {"rmse": rmse, "mean": rmse - 0.1, "median": rmse - 0.2, "p90": rmse + 0.5,
            "reflected": False}


def make_phone_run(root):
    """A run folder of `wifislam fit` on phone walks (fit.json as write_fit_outputs writes it
    for a map in metres, placed by anchors), stopped at the iteration limit."""
    run = make_run_dir(root, train_name="2 walks from 2 paths")
    model = json.loads((run / "model.json").read_text())
    model["fit"].update(converged=False, message="STOP: TOTAL NO. OF ITERATIONS REACHED LIMIT")
    (run / "model.json").write_text(json.dumps(model))
    fit = json.loads((run / "fit.json").read_text())
    fit.update(converged=False, message="STOP: TOTAL NO. OF ITERATIONS REACHED LIMIT",
               solver="lbfgs", relative_change_last_50=1.5e-4, latent_units="m",
               ate_m=_ate(1.16), ate_metric_m=_ate(1.16), ate_rigid_m=_ate(1.2),
               ate_absolute_m=_ate(3.59), anchors={"file": "anchors.csv", "count": 2})
    fit["data"].update(segments=2, inertial={
        "walks": 2, "streams": {"accel": 50.00004, "gyro": 100.00006,
                                "orientation": {"rate_hz": 50.0, "samples": 18000}}})
    (run / "fit.json").write_text(json.dumps(fit))
    return run, FitSummary.from_dict(fit)


def test_phone_run_shows_inertial_streams_as_a_table(tmp_path):
    run, _ = make_phone_run(tmp_path / "phone")
    page = write_report(run).read_text(encoding="utf-8")
    streams = table_with(page, "Stream")
    assert row_of(streams, "accelerometer") == {"Stream": "accelerometer",
                                                 "Median rate (Hz)": "50.0", "Samples": "\u2014"}
    assert row_of(streams, "orientation")["Samples"] == "18 000"  # thin space read as " "
    assert "2 of 2 walks have inertial streams." in page
    assert '"streams"' not in page and "Inertial" not in kv(page)  # no raw JSON row


def test_phone_run_puts_the_rigid_and_anchored_ate_first(tmp_path):
    run, _ = make_phone_run(tmp_path / "phone")
    page = write_report(run).read_text(encoding="utf-8")
    ate = table_with(page, "Mirrored")
    assert [r[0] for r in ate[1:]] == ["rigid (rotation, translation)", "no alignment (anchors)",
                                       "similarity (rotation, translation, scale)"]
    assert row_of(ate, "rigid")["RMSE"] == "1.20" and row_of(ate, "no alignment")["RMSE"] == "3.59"
    # for a map in metres the kernel-metric rows (the same numbers again) mean nothing
    assert "metric map" not in page and "kernel length scale" not in page
    assert "Anchors: 2 from anchors.csv" in page
    summary = re.search(r'<p class="summary">([^<]*)</p>', page).group(1)
    assert ("training map ATE 1.20 m after a rigid transform, 3.59 m with no alignment "
            "(anchors), 1.16 m after a similarity") in summary
    assert "The map of the training scans in metres" in page  # trajectory.png's caption


def test_phone_run_says_which_walks_it_joined_and_could_not_place(tmp_path):
    run, _ = make_phone_run(tmp_path / "phone")
    fit = json.loads((run / "fit.json").read_text())
    fit.update(walks=6, walks_joined=2, walks_not_joined=["w3", "w4", "w5", EVIL],
               walks_not_placed=[EVIL], walks_placed_alone=["w5"])
    (run / "fit.json").write_text(json.dumps(fit))
    page = write_report(run).read_text(encoding="utf-8")
    assert ("Walks: 2 of 6 joined into one map by WiFi closures the map agrees with; 2 more tied "
            "to other walks by such closures, their groups placed by the radio model; 1 placed "
            "by the radio model alone, no closure the map agrees with (their place the least "
            "sure); 1 not placed") in page
    assert "&lt;em&gt;x" in page and EVIL not in page
    del fit["walks_placed_alone"]  # a run written before the tied walks were told apart
    (run / "fit.json").write_text(json.dumps(fit))
    page = write_report(run).read_text(encoding="utf-8")
    assert "joined into one map by WiFi closures the map agrees with; 3 not joined, placed by " \
           "the radio model; 1 not placed" in page
    fit.update(walks=5, walks_not_joined=[], walks_not_placed=[], walks_placed_alone=[],
               walks_joined=5)
    (run / "fit.json").write_text(json.dumps(fit))
    page = write_report(run).read_text(encoding="utf-8")
    assert "Walks: 5 of 5 joined into one map" in page and "not placed" not in page


def test_phone_run_says_how_the_fit_ended_as_the_cli_does(tmp_path):
    run, summary = make_phone_run(tmp_path / "phone")
    page = write_report(run).read_text(encoding="utf-8")
    note = summary.stop_note()
    assert note.startswith("stopped at the iteration limit; the objective moved by 1.5e-04")
    assert "not converged" not in page
    assert "60 iterations in 12.34 s, stopped at the iteration limit;" in page  # the summary
    assert kv(page)["How it ended"] == note


def test_the_cli_prints_the_records_stop_note():
    import wifislam.cli.fit as cli_fit

    assert not hasattr(cli_fit, "_stop_note")  # one wording, in records.py
    assert FitSummary(converged=True).stop_note() == "converged"
    assert FitSummary(converged=False, relative_change_last_50=1e-6).stop_note().endswith(
        "settled, more iterations change little")


def test_uw_run_summary_names_the_metric_map_and_no_cli_hint(tmp_path):
    run = make_run_dir(tmp_path / "uw")
    fit = json.loads((run / "fit.json").read_text())
    fit.update(fit_scans="lap 1 of uw-floor: 215 of 394 scans; --all-scans for all",
               ate_metric_m=_ate(3.33))
    (run / "fit.json").write_text(json.dumps(fit))
    page = write_report(run).read_text(encoding="utf-8")
    assert kv(page)["Fitted on"] == "lap 1 of uw-floor: 215 of 394 scans"
    assert "--all-scans" not in page
    assert "training map ATE 2.35 m after a similarity (3.33 m in the kernel metric)" in page


# ----------------------------------------------------------------------------- phone reproduce


def _phone_group(walks: int = 2, n: int = 30) -> ScanTrace:
    """A group of ``walks`` walks, each an L-shaped path with ground truth."""
    t = np.arange(walks * n, dtype=float)
    s = np.tile(np.arange(n, dtype=float), walks)
    shift = np.repeat(np.arange(walks), n)[:, None]
    pos = np.c_[np.minimum(s, n / 2), np.maximum(s - n / 2, 0)] + shift
    rng = np.random.default_rng(0)
    return ScanTrace(rssi=rng.uniform(-90, -40, (len(t), 4)), times=t,
                     ap_ids=tuple(f"ap{i}" for i in range(4)), positions=pos, name="simfloor",
                     segment=np.repeat(np.arange(walks), n),
                     segment_names=tuple(f"walk{k}" for k in range(walks)))


@pytest.fixture(scope="module")
def phone_reproduce(tmp_path_factory):
    """A `reproduce` folder of the phone experiment, written by run_phone_groups with each
    method's map faked (the truth, bent a little more by each method) and a small stand-in for
    each group's figure: the layout of results.json as the experiment writes it."""
    from wifislam.workflow.experiment import phone_figures, phones

    bend = {key: 0.1 * (k + 1) for k, key in enumerate(phones.PHONE_METHODS)}

    def fake_fit(spec, trace, seed, max_iter):
        X = trace.positions + bend[spec.key] * np.sin(np.arange(trace.n_scans))[:, None]
        return X, ({"joined_graph": 1.0} if spec.key == "graphslam" else {})

    out = tmp_path_factory.mktemp("phones") / "rep"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(phones, "_fit_map", fake_fit)
        mp.setattr(phones, "_check_group", lambda name, trace: None)  # no inertial streams here
        mp.setattr(phone_figures, "draw_group_maps", lambda path, *a: _png(path))
        res = phones.run_phone_groups({"simfloor": _phone_group(),
                                       "other" + EVIL: _phone_group(3)},
                                      out, verbose=False, quick=True)
    return out, res


def test_phone_reproduce_renders_its_table_per_group(phone_reproduce):
    out, res = phone_reproduce
    page = write_report(out).read_text(encoding="utf-8")
    assert "<title>wifislam report \u2014 simfloor, other&lt;em&gt;x (phone reproduce, " \
           "5 methods)</title>" in page
    for wrong in ("0 methods", "No fit summary available", "has no &#x27;methods&#x27; table",
                  "'methods' table", EVIL):
        assert wrong not in page
    sim = "Joint map ATE, similarity (m)"
    groups = [t for t in tables(page) if t and t[0][:2] == ["Method", sim]]
    assert len(groups) == 2
    summary = res["summary"]["simfloor"]["methods"]
    graph = row_of(groups[0], "Pose graph (GraphSLAM)")
    assert graph[sim] == f"{summary['graphslam']['ate_sim_m']['mean']:.2f}"
    assert graph["Joint map ATE, rigid (m)"] == f"{summary['graphslam']['ate_rigid_m']['mean']:.2f}"
    assert graph["Ratio to no-information"] == f"{summary['graphslam']['ratio']['mean']:.2f}"
    assert graph["Walks joined"] == "2 of 2 (own: 2 of 2)"
    assert graph["Walk shape ATE, median (m)"] == \
        f"{summary['graphslam']['walk_shape_m']['mean']:.2f}"
    wifi = row_of(groups[0], "DGLVM q=2, WiFi only")
    assert wifi["Joint map ATE, rigid (m)"] == "\u2014"  # a latent map has no rigid ATE
    assert row_of(groups[1], "DGLVM + odometry")["Walks joined"] == "3 of 3"
    # the best joint map in bold; pdr-walk (aligned to each walk's truth) is not a joint map
    best = f"{summary['wifi-dglvm']['ate_sim_m']['mean']:.2f}"
    assert f'<span class="best">{best}</span>' in page
    # per-walk shape ATE, first seed
    walks = table_with(page, "Walk")
    row = next(r for r in json.loads((out / "results.json").read_text())["rows"]
               if r["group"] == "simfloor" and r["method"] == "graphslam")
    assert row_of(walks, "walk1")["Pose graph (GraphSLAM)"] == f"{row['walks'][1]['shape_m']:.2f}"
    data = table_with(page, "Scans with ground truth")
    assert row_of(data, "simfloor")["Walks"] == "2" and row_of(data, "simfloor")["Scans"] == "60"
    assert "joint maps of 5 phone walks in 2 groups by 5 methods" in page


def test_phone_reproduce_figures_are_captioned_and_wide(phone_reproduce):
    out, _ = phone_reproduce
    page = write_report(out).read_text(encoding="utf-8")
    fig = re.search(r'<figure class="wide"><img [^>]*><figcaption>([^<]*)<span class="n">'
                    r"fig_simfloor_maps.png", page)
    assert fig and fig.group(1).startswith("Joint maps of simfloor: each method")


# ----------------------------------------------------------------------------- fit-many


def test_fit_many_index_shows_readable_cards_linked_to_each_report(tmp_path):
    out = tmp_path / "many"
    phone, _ = make_phone_run(out / "phone")
    write_report(phone)
    uw = make_run_dir(out / "uw")
    write_report(uw)
    (out / "bad").mkdir()
    results = [FloorResult.from_summary("phone", "done", FitSummary.read(phone / "fit.json"),
                                        wall_time_s=20.0),
               FloorResult.from_summary("uw", "skipped", FitSummary.read(uw / "fit.json")),
               FloorResult("bad", "failed", error="bad.csv, line 3: " + EVIL)]
    write_summary(out, results)
    index = (out / "index.html").read_text(encoding="utf-8")
    cards = re.findall(r'<figure class="floor">(.*?)</figure>', index)
    assert len(cards) == 3
    # the map links to the floor's report and is drawn large, its key number under it
    assert '<a href="phone/report.html"><img src="phone/trajectory.png"' in cards[0]
    assert 'width="220"' not in index and "minmax(480px" in index
    assert "map ATE 1.20 m (rigid, metres), 3.59 m as anchored" in cards[0]
    assert "map ATE 2.35 m (similarity)" in cards[1]
    assert "failed: bad.csv, line 3: &lt;em&gt;x" in cards[2] and "<img" not in cards[2]
    assert EVIL not in index
    assert table_with(index, "status")[1][:2] == ["phone", "done"]  # the summary table stays
