"""End-to-end run of the experiment protocol (wifislam.workflow.experiment) on a simulated floor."""

import json

import numpy as np
import pytest

from wifislam.data.simulator import simulate
from wifislam.workflow import experiment as protocol


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    keys = ["knn1", "isomap", "gplvm", "bgplvm-dyn-q2", "dglvm-q2", "dglvm-q2-motion"]
    payload = protocol.run_experiment(simulated=True, out=out, runs=1, methods=keys,
                                      workers=1, verbose=False, max_iter=120)
    return out, payload, keys


def _random_placement_error(train_pos, test_pos, seed=0):
    """Mean error when each test scan is given a random training scan's position."""
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(train_pos), size=(200, len(test_pos)))
    return float(np.linalg.norm(train_pos[picks] - test_pos[None], axis=2).mean())


def test_outputs_written(sim_run):
    out, payload, keys = sim_run
    for name in ("results.json", "results.md", "fig2_latent_priors.png", "fig3_trajectories.png",
                 "fig4_errors.png", "fig_error_cdf.png", "fig1_signal_map.png"):
        assert (out / name).stat().st_size > 0, name
    saved = json.loads((out / "results.json").read_text())
    assert set(saved["methods"]) == set(keys)
    for k in keys:
        for direction in ("forward", "reverse"):
            d = saved["methods"][k][direction]
            assert len(d["nn_error_m"]["runs"]) == 1
            assert np.isfinite(d["nn_error_m"]["mean"])
    md = (out / "results.md").read_text()
    assert "DGLVM q=2" in md and "| method |" in md and "corners ° fwd" in md
    assert "DGLVM q=2 with the motion prior (not in the paper) vs without" in md
    # the corner-angle metric: the simulated loop has right-angled corners, every map is scored
    run = saved["methods"]["dglvm-q2"]["forward"]["per_run"][0]
    c = run["corners_train"]
    assert c["n_corners"] >= 3 and all(abs(a - 90) < 15 for a in c["true_deg"])
    assert 0 <= c["mean_abs_error_deg"] <= 180
    assert saved["methods"]["dglvm-q2"]["forward"]["corners_train_deg"]["runs"] == [
        c["mean_abs_error_deg"]]
    # the other lap: the inferred trajectory, and the labelled estimates (the reference)
    for k in ("dglvm-q2", "knn1"):
        ct = saved["methods"][k]["forward"]["per_run"][0]["corners_test"]
        assert ct["n_corners"] >= 3 and 0 <= ct["mean_abs_error_deg"] <= 180, k


def test_label_free_methods_beat_random_placement(sim_run):
    _, payload, keys = sim_run
    trace = simulate(seed=0)
    random_nn = _random_placement_error(trace.train.positions, trace.test.positions)
    # a random 2-D "map": ATE of random points against the walk, after the same alignment
    from wifislam.evaluation.metrics import absolute_trajectory_error

    rng = np.random.default_rng(0)
    random_ate = np.mean([absolute_trajectory_error(rng.standard_normal((trace.train.n_scans, 2)),
                                                    trace.train.positions)["rmse"]
                          for _ in range(5)])
    for k in keys:
        if not protocol.METHODS[k].label_free:
            continue
        fwd = payload.methods[k]["forward"]
        assert fwd["nn_error_m"]["mean"] < 0.5 * random_nn, k
        assert fwd["ate_train_m"]["mean"] < 0.8 * random_ate, k


def test_labelled_reference_is_deterministic_single_run(sim_run):
    _, payload, _ = sim_run
    knn = payload.methods["knn1"]
    assert knn["deterministic"] and not knn["label_free"]
    assert knn["forward"]["nn_error_m"]["std"] == 0.0


def test_unknown_method_is_a_clear_error(tmp_path):
    from wifislam.errors import WifiSlamError

    with pytest.raises(WifiSlamError, match="unknown methods"):
        protocol.run_experiment(simulated=True, out=tmp_path, methods=["nope"], verbose=False)


def test_paired_verdict_needs_a_difference_beyond_the_seed_spread():
    from wifislam.evaluation.comparison import paired_verdict

    # the UW case of a 0.02 m difference with 0.2 m spread: no verdict either way
    a = [2.10, 2.55, 2.20, 2.05, 2.60, 2.24]
    b = [2.40, 2.20, 2.50, 2.00, 2.35, 2.41]
    assert paired_verdict(a, b).startswith("**no different**")
    # consistently lower by 0.3 m: better; and the other way round: worse
    lower = [x - 0.3 + 0.01 * i for i, x in enumerate(b)]
    assert paired_verdict(lower, b).startswith("**better**")
    assert paired_verdict(b, lower).startswith("**worse**")
    assert "+0.00" not in paired_verdict(lower, b) and "-0.2" in paired_verdict(lower, b)
    assert paired_verdict([2.0], [2.5]).startswith("**not judged**")
    assert paired_verdict([], []).startswith("**not compared**")


def test_preprocessing_of_the_gp_models_is_set_and_recorded(tmp_path, monkeypatch):
    from wifislam.errors import WifiSlamError
    from wifislam.models import registry as pipeline

    made = []
    real = pipeline.make_model
    monkeypatch.setattr(pipeline, "make_model",
                        lambda method, **kw: made.append((method, kw.get("preprocessing"))) or
                        real(method, **kw))
    payload = protocol.run_experiment(simulated=True, out=tmp_path, runs=1, workers=1,
                                      methods=["knn1", "isomap", "dglvm-q2"], verbose=False,
                                      max_iter=20, preprocessing="nan-floor")
    assert sorted(set(made)) == [("dglvm", "nan-floor"), ("isomap", None)]
    assert payload.settings["preprocessing"] == {"gp_models": "nan-floor", "others": "uw-classic"}
    assert "GP models with `nan-floor` preprocessing" in (tmp_path / "results.md").read_text()
    assert np.isfinite(payload.methods["dglvm-q2"]["forward"]["nn_error_m"]["mean"])
    with pytest.raises(WifiSlamError, match="unknown preprocessing 'nope'"):
        protocol.run_experiment(simulated=True, out=tmp_path, preprocessing="nope", verbose=False)
