"""The paper's figures of the experiment (figs. 1-4 and the error CDF), from the runs' data."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...data.trace import ScanTrace
from ...evaluation.corners import corner_angles
from .specs import FIG2, FIG3, METHODS

__all__ = ["draw_figures"]


def draw_figures(out: Path, results, summary, lap1: ScanTrace, keys):
    from .. import figures

    def fig_data(key):
        r = results.get(key, {}).get("forward", {}).get(0)
        return None if r is None else r.get("figure")

    sig = fig_data("dglvm-q2") or fig_data("bgplvm-dyn-q2")
    if sig and "signal_map" in sig:
        s = sig["signal_map"]
        fig = figures.plot_signal_map(
            np.array(s["gx"]), np.array(s["gy"]), np.array(s["mean"]), np.array(s["std"]),
            lap1.positions, title="GP signal map (DGLVM q=2, latent plane aligned to metres)",
            ap_label=s["ap"], xlabel="x (m)", ylabel="y (m)", segment=lap1.segment)
        figures.save_figure(fig, out / "fig1_signal_map.png")
    panels = []
    for key, title in FIG2:
        d = fig_data(key)
        if d:
            t = np.array(d["times"])
            panels.append((title, np.array(d["latent"]), t - t[0], np.array(d["latent_var"])))
    if panels:
        figures.save_figure(figures.plot_latent_panels(panels), out / "fig2_latent_priors.png")
    ok = np.isfinite(lap1.positions).all(axis=1)  # fig. 3 marks the true corners of lap 1
    true_corners = None
    if ok.sum() >= 3:
        truth = lap1.positions[ok]
        true_corners = np.flatnonzero(ok)[corner_angles(truth, truth)["corners"]]
    for suffix, field, fname in (("", "ate_train_m", "fig3_trajectories.png"),
                                 ("_metric", "ate_train_metric_m", "fig3_trajectories_metric.png")):
        trajs, errs, corners = {}, {}, {}
        for key in FIG3:
            d = fig_data(key)
            if d:
                label = METHODS[key].label + (" (metric)" if suffix else "")
                run0 = summary[key]["forward"]["per_run"][0]
                trajs[label] = np.array(d["aligned" + suffix])
                errs[label] = run0[field]["rmse"]
                c = run0.get("corners_train" + suffix)
                corners[label] = c["mean_abs_error_deg"] if c else None
        if trajs:
            fig = figures.plot_aligned_trajectories(lap1.positions, trajs, errs, corners=corners,
                                                    corner_scans=true_corners)
            figures.save_figure(fig, out / fname)
    bars = {summary[k]["label"]: summary[k]["forward"]["nn_error_m"] for k in keys
            if "forward" in summary[k] and summary[k]["label_free"]}
    refs = {summary[k]["label"]: summary[k]["forward"]["nn_error_m"]["mean"] for k in keys
            if "forward" in summary[k] and not summary[k]["label_free"]}
    if bars:
        figures.save_figure(figures.plot_method_errors(bars, reference_lines=refs or None,
                                                       title="lap 1 -> lap 2, paper protocol"),
                            out / "fig4_errors.png")
    cdf = {}
    for k in keys:
        r = results.get(k, {}).get("forward", {}).get(0)
        if r is not None:
            cdf[METHODS[k].label] = np.array(r["errors"])
    if cdf:
        figures.save_figure(figures.plot_error_cdf(cdf, title="error CDF, lap 1 -> lap 2 (seed 0)"),
                            out / "fig_error_cdf.png")
