"""The experiment's summary: means over seeds and the markdown table, with the paired verdicts
of :func:`wifislam.evaluation.comparison.paired_verdict`."""

from __future__ import annotations

import numpy as np

from ...evaluation.comparison import paired_verdict
from .specs import METHODS

__all__ = ["summarise", "markdown", "preprocessing_note"]


def preprocessing_note(settings) -> str:
    pp = settings.get("preprocessing")  # absent in results.json files of earlier versions
    if not pp or pp["gp_models"] == pp["others"]:
        return ""
    return (f"; GP models with `{pp['gp_models']}` preprocessing (Isomap and the labelled "
            f"references with `{pp['others']}`)")


def _agg(values):
    v = np.asarray([x for x in values if x is not None], float)
    return {"mean": float(v.mean()), "std": float(v.std()), "runs": v.tolist()} if v.size else None


def summarise(results, keys, runs):
    out = {}
    for key in keys:
        spec = METHODS[key]
        entry = {"label": spec.label, "label_free": spec.label_free,
                 "deterministic": spec.deterministic}
        for direction, by_seed in results.get(key, {}).items():
            rs = [by_seed[s] for s in sorted(by_seed)]
            d = {
                "nn_error_m": _agg([r["nn_error_m"]["mean"] for r in rs]),
                "nn_median_m": _agg([r["nn_error_m"]["median"] for r in rs]),
                "nn_p90_m": _agg([r["nn_error_m"]["p90"] for r in rs]),
                "fit_time_s": _agg([r["fit_time_s"] for r in rs]),
                "per_run": [{k: v for k, v in r.items() if k not in ("errors", "figure")} for r in rs],
            }
            d["corners_test_deg"] = _agg([r["corners_test"]["mean_abs_error_deg"]
                                          if r.get("corners_test") else None for r in rs])
            if spec.label_free:
                for k in ("ate_train_m", "ate_test_m", "ate_train_metric_m", "ate_test_metric_m"):
                    d[k] = _agg([r[k]["rmse"] for r in rs])
                for k in ("corners_train", "corners_train_metric"):
                    d[k + "_deg"] = _agg([r[k]["mean_abs_error_deg"] if r.get(k) else None
                                          for r in rs])
                d["objective"] = _agg([r.get("objective") for r in rs])
            entry[direction] = d
        out[key] = entry
    return out


def _pm(d, digits=2):
    if not d:
        return "—"
    return f"{d['mean']:.{digits}f} ± {d['std']:.{digits}f}" if d["std"] > 0 else f"{d['mean']:.{digits}f}"


def markdown(payload, keys) -> str:
    m = payload["methods"]
    data = payload["data"]
    runs = payload["settings"]["runs"]
    lines = [
        f"# wifislam reproduce: {data['name']}",
        "",
        f"{data['scans']} scans x {data['aps']} APs; train {data['train_scans']} / test "
        f"{data['test_scans']} scans; {runs} runs (seeds 0-{runs - 1}); "
        f"{payload['total_time_s']:.0f} s on {payload['machine']['cpus']} CPUs"
        + (" — QUICK MODE (few iterations): not the real numbers" if payload["settings"]["quick"] else "")
        + preprocessing_note(payload["settings"]),
        "",
        "Metrics (metres, mean ± std over runs). **NN**: the paper's protocol (nearest training "
        "latent point's ground truth), mean error over the test scans. **ATE**: RMS absolute "
        "trajectory error of the 2-D latent trajectory (for q > 2 the two dimensions that "
        "spread the scans most in the kernel's metric: ARD weight x variance) after the best "
        "similarity transform onto the ground truth (train = the fitted lap; test = the inferred "
        "other lap). **ATE metric**: the same for the map in the "
        "kernel's metric (each dimension divided by its ARD length scale). **Corners**: mean "
        "absolute error (degrees) of the turn angles of the aligned training map at the corners "
        "of the ground-truth path (turns of at least 50 degrees between lines fitted to the 6 m "
        "before and after; `wifislam.evaluation.corners`), for the map and the map in the kernel "
        "metric; fig. 3 marks the corner scans on the truth and on each map. **Corners test**: "
        "the same for the other lap (the inferred latent trajectory, or the labelled methods' "
        "position estimates; kNN's are training positions, which lie on the true corridors). "
        "Labelled methods train on ground truth (the ceiling).",
        "",
        "| method | NN fwd | NN median fwd | NN p90 fwd | ATE train fwd | ATE metric train fwd "
        "| corners ° fwd | corners ° metric fwd | ATE test fwd | corners ° test fwd | NN rev "
        "| ATE train rev | fit s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k in keys:
        e = m[k]
        f, r = e.get("forward", {}), e.get("reverse", {})
        lines.append(
            f"| {e['label']} | {_pm(f.get('nn_error_m'))} | {_pm(f.get('nn_median_m'))} | "
            f"{_pm(f.get('nn_p90_m'))} | {_pm(f.get('ate_train_m'))} | "
            f"{_pm(f.get('ate_train_metric_m'))} | {_pm(f.get('corners_train_deg'), 0)} | "
            f"{_pm(f.get('corners_train_metric_deg'), 0)} | {_pm(f.get('ate_test_m'))} | "
            f"{_pm(f.get('corners_test_deg'), 0)} | "
            f"{_pm(r.get('nn_error_m'))} | {_pm(r.get('ate_train_m'))} | "
            f"{_pm(f.get('fit_time_s'), 1)} |"
        )
    free = [k for k in keys if m[k]["label_free"] and "forward" in m[k]]
    if free:
        best_nn = min(free, key=lambda k: m[k]["forward"]["nn_error_m"]["mean"])
        best = {f: min(free, key=lambda k: m[k]["forward"][f]["mean"])
                for f in ("ate_train_m", "ate_train_metric_m")}
        lines += ["", f"Best label-free method by NN error (forward): **{m[best_nn]['label']}** "
                      f"({_pm(m[best_nn]['forward']['nn_error_m'])} m); by map ATE: "
                      f"**{m[best['ate_train_m']]['label']}** "
                      f"({_pm(m[best['ate_train_m']]['forward']['ate_train_m'])} m); by map ATE in "
                      f"the kernel metric: **{m[best['ate_train_metric_m']]['label']}** "
                      f"({_pm(m[best['ate_train_metric_m']]['forward']['ate_train_metric_m'])} m)."]
        if "dglvm" in m and "bgplvm-dyn" in m and "forward" in m["dglvm"]:
            d, b = m["dglvm"]["forward"], m["bgplvm-dyn"]["forward"]
            verdict = paired_verdict(d["nn_error_m"]["runs"], b["nn_error_m"]["runs"])
            lines += ["", f"DGLVM (q=10) vs the Bayesian GPLVM with the same dynamics prior: NN "
                          f"{_pm(d['nn_error_m'])} vs {_pm(b['nn_error_m'])} m, ATE "
                          f"{_pm(d['ate_train_m'])} vs {_pm(b['ate_train_m'])} m: by NN error "
                          f"the diversity prior is {verdict}."]
        if "dglvm-q2-motion" in m and "dglvm-q2" in m and "forward" in m["dglvm-q2"]:
            a, b = m["dglvm-q2-motion"]["forward"], m["dglvm-q2"]["forward"]
            nn = paired_verdict(a["nn_error_m"]["runs"], b["nn_error_m"]["runs"])
            ate = paired_verdict(a["ate_train_metric_m"]["runs"], b["ate_train_metric_m"]["runs"])
            lines += ["", f"DGLVM q=2 with the motion prior (not in the paper) vs without: NN "
                          f"{_pm(a['nn_error_m'])} vs {_pm(b['nn_error_m'])} m: {nn}; map ATE in "
                          f"the kernel metric {_pm(a['ate_train_metric_m'])} vs "
                          f"{_pm(b['ate_train_metric_m'])} m: {ate}; corners "
                          f"{_pm(a.get('corners_train_metric_deg'), 0)} vs "
                          f"{_pm(b.get('corners_train_metric_deg'), 0)} degrees."]
    lines += ["", "Figures: fig1_signal_map.png, fig2_latent_priors.png, fig3_trajectories.png, "
                  "fig3_trajectories_metric.png, "
                  "fig4_errors.png, fig_error_cdf.png.", ""]
    return "\n".join(lines)
