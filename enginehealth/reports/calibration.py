"""The files of ``enginehealth calibrate`` (format only: the numbers come from the fit).

``engine.toml``       the calibrated configuration (``jobs.calibrate.engine_toml``)
``calibration.csv``   one row per parameter and gain: prior, estimate, 95 % interval,
                      posterior over prior spread, identified, fitted, information
``fit.csv``           one row per record, component and feature: measured, its sigma, the
                      nominal and the calibrated model, their residuals in sigma
``calibration.md``    the same for reading, with the records, the fit per component, the
                      correlations and the held-out check
``levels.png``        measured, nominal and calibrated sector and order-band levels
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from enginehealth.calibration.features import feature_kinds
from enginehealth.calibration.fit import IDENTIFIED_RATIO
from enginehealth.fileio import atomic_file
from enginehealth.inference.diagnosis.synchronous import N_SECTORS

#: Columns of calibration.csv.
PARAMETER_COLUMNS = ("kind", "group", "name", "prior", "prior_sd", "prior_value", "estimate",
                     "lo95", "hi95", "spread_ratio", "identified", "fitted", "information",
                     "moved_sd")
#: Columns of fit.csv.
FIT_COLUMNS = ("record", "rpm", "load", "component", "feature", "measured_mm_s",
               "measured_log", "sigma_log", "nominal_log", "calibrated_log", "z_nominal",
               "z_calibrated")
DPI = 110

__all__ = ["FIT_COLUMNS", "PARAMETER_COLUMNS", "fit_table", "parameter_table",
           "write_calibration"]


def parameter_table(outcome: Any) -> pd.DataFrame:
    """calibration.csv: parameters (fitted first), then path and sensor gains."""
    rows = []
    for p in outcome.result.parameters:
        rows.append({"kind": "parameter", "group": p.group, "name": p.name,
                     "prior": p.prior.kind, "prior_sd": p.prior.sd,
                     "prior_value": p.prior_value, "estimate": p.estimate, "lo95": p.lo95,
                     "hi95": p.hi95, "spread_ratio": p.spread_ratio,
                     "identified": p.identified, "fitted": p.fitted,
                     "information": p.information, "moved_sd": p.moved_sd})
    for g in outcome.result.gains:
        rows.append({"kind": "path_gain", "group": "sensors",
                     "name": f"{g.component}_path_gain", "prior": "lognormal",
                     "prior_sd": math.nan, "prior_value": g.path_prior,
                     "estimate": g.path_estimate, "lo95": g.path_lo95, "hi95": g.path_hi95,
                     "spread_ratio": g.path_ratio,
                     "identified": g.path_ratio <= IDENTIFIED_RATIO, "fitted": True,
                     "information": math.nan,
                     "moved_sd": math.nan})
        rows.append({"kind": "sensor_gain", "group": "sensors", "name": g.component,
                     "prior": "lognormal", "prior_sd": math.nan, "prior_value": 1.0,
                     "estimate": g.sensor_estimate, "lo95": g.sensor_lo95,
                     "hi95": g.sensor_hi95, "spread_ratio": g.sensor_ratio,
                     "identified": g.sensor_ratio <= IDENTIFIED_RATIO, "fitted": True,
                     "information": math.nan, "moved_sd": math.nan})
    return pd.DataFrame(rows, columns=list(PARAMETER_COLUMNS))


def fit_table(outcome: Any) -> pd.DataFrame:
    """fit.csv: every feature of every record, measured against both models."""
    r = outcome.result
    kinds = feature_kinds()
    rows = []
    for point, nom, cal, sigma in zip(r.points, r.nominal, r.calibrated, r.sigma, strict=True):
        f = point.features
        for i, name in enumerate(f.names):
            comp = name.split(":", 1)[0]
            rows.append({"record": point.name, "rpm": point.rpm, "load": point.load,
                         "component": comp, "feature": kinds[i % len(kinds)],
                         "measured_mm_s": f.levels[i], "measured_log": f.values[i],
                         "sigma_log": sigma[i], "nominal_log": nom.values[i],
                         "calibrated_log": cal.values[i],
                         "z_nominal": (nom.values[i] - f.values[i]) / sigma[i],
                         "z_calibrated": (cal.values[i] - f.values[i]) / sigma[i]})
    return pd.DataFrame(rows, columns=list(FIT_COLUMNS))


def _md(df: pd.DataFrame, floatfmt: str = ".4g") -> str:
    from tabulate import tabulate

    return tabulate(df.to_numpy().tolist(), headers=list(df.columns), tablefmt="github",
                    floatfmt=floatfmt)


def _summary_by_component(fit: pd.DataFrame) -> pd.DataFrame:
    """Per record and component: the rms residual in sigma and the overall level's ratio,
    nominal and calibrated (a loop over the groups: ``groupby.apply(include_groups=)``
    needs pandas 2.2, the floor is 2.1)."""
    rows = []
    for (record, component), d in fit.groupby(["record", "component"], sort=False):
        overall = d[d["feature"] == "overall"].iloc[0]
        rows.append({"record": record, "component": component,
                     "rms z nominal": float(np.sqrt(np.mean(d["z_nominal"] ** 2))),
                     "rms z calibrated": float(np.sqrt(np.mean(d["z_calibrated"] ** 2))),
                     "overall nominal / measured": float(np.exp(
                         overall["nominal_log"] - overall["measured_log"])),
                     "overall calibrated / measured": float(np.exp(
                         overall["calibrated_log"] - overall["measured_log"]))})
    return pd.DataFrame(rows)


def calibration_markdown(outcome: Any, params: pd.DataFrame, fit: pd.DataFrame) -> str:
    """calibration.md."""
    r = outcome.result
    fitted = params[(params["kind"] == "parameter") & params["fitted"]]
    rest = params[(params["kind"] == "parameter") & ~params["fitted"]]
    gains = params[params["kind"] != "parameter"]
    lines = [f"# Calibration of engine {outcome.engine}, {outcome.date}", "",
             "The model fitted to the healthy records below (maximum a posteriori, "
             "regularised by each parameter's prior; `enginehealth parameters` lists the "
             "priors). Use `engine.toml` as `--config` of every command to judge this "
             "engine against its calibrated twin.", "", "## Records", ""]
    lines += [f"- `{p.source}`: {p.rpm:g} rpm, load {p.load:g}, channels "
              f"{', '.join(p.components)}" for p in r.points]
    lines += ["", "## Fit", "",
              f"Data misfit (half the sum of squared residuals in sigma): "
              f"{r.cost_before:.4g} with the nominal model, {r.cost_after:.4g} calibrated, "
              f"over {int(sum(s.size for s in r.sigma))} features; "
              f"{r.evaluations} model evaluations; solver: {r.message}", "",
              _md(_summary_by_component(fit), ".3g"), ""]
    lines += ["## Fitted parameters", "",
              f"Identified: the records narrowed the prior's spread to at most "
              f"{IDENTIFIED_RATIO:g} of it (`spread_ratio`). Information: what the "
              "parameter adds to those before it (screening at the prior, sigma per prior "
              "sd).", "",
              _md(fitted[["group", "name", "prior_value", "estimate", "lo95", "hi95",
                          "spread_ratio", "identified", "moved_sd", "information"]]), "",
              "## Gains of each channel", "",
              "A channel's level is its transmission path's gain (the engine) times its "
              "sensor's (the measuring chain); one record sees only their product, so the "
              "split follows the priors (path x/÷1.65, sensor x/÷1.05) until a sensor is "
              "replaced or calibrated on its own.", "",
              _md(gains[["kind", "name", "prior_value", "estimate", "lo95", "hi95",
                         "spread_ratio"]]), ""]
    if r.correlations:
        lines += ["## Correlations of the estimates", "",
                  _md(pd.DataFrame(r.correlations, columns=["a", "b", "correlation"]),
                      ".2f"), ""]
    if outcome.held_out:
        lines += ["## Held-out check", "",
                  "Each record predicted by the model calibrated on the others.", "",
                  _md(pd.DataFrame([{"record left out": h.point,
                                     "rms z": h.rms_standardised,
                                     **{f"{c} overall predicted / measured": v
                                        for c, v in h.overall_ratio.items()}}
                                    for h in outcome.held_out]), ".3g"), ""]
    lines += ["## Not fitted", "",
              "Parameters with a prior that the records do not tell apart from the fitted "
              "ones: they keep their prior value and spread.", "",
              _md(rest[["group", "name", "prior_value", "information"]]), ""]
    if outcome.notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in outcome.notes] + [""]
    return "\n".join(lines)


def plot_levels(path: str | Path, outcome: Any) -> None:
    """levels.png: per record and component, measured (with 2 se), nominal and
    calibrated levels of the 16 sectors and the order bands."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    r = outcome.result
    kinds = feature_kinds()
    k = len(kinds)
    n_comp = max(len(p.components) for p in r.points)
    fig = Figure(figsize=(2.6 * n_comp + 0.6, 2.3 * len(r.points) + 0.9), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(r.points), n_comp, squeeze=False)
    x = np.arange(k)
    for row, (p, nom, cal) in enumerate(zip(r.points, r.nominal, r.calibrated, strict=True)):
        for col in range(n_comp):
            ax = axes[row, col]
            if col >= len(p.components):
                ax.set_axis_off()
                continue
            sl = slice(col * k, (col + 1) * k)
            f = p.features
            ax.errorbar(x, np.exp(f.values[sl]), yerr=2 * f.se[sl] * np.exp(f.values[sl]),
                        fmt="o", ms=3, color="black", lw=0.8, label="measured (± 2 se)")
            ax.plot(x, np.exp(nom.values[sl]), "s", ms=3, color="tab:red", mfc="none",
                    label="nominal model")
            ax.plot(x, np.exp(cal.values[sl]), "^", ms=3, color="tab:blue",
                    label="calibrated")
            ax.set_yscale("log")
            ax.axvline(N_SECTORS + 0.5, color="0.7", lw=0.6)
            ax.set_xticks([0, 4, 8, 12, 16, (N_SECTORS + 1 + k - 1) / 2])
            ax.set_xticklabels(["all", "s3", "s7", "s11", "s15", "orders"], fontsize=7)
            ax.tick_params(labelsize=7)
            ax.set_title(f"{p.components[col]}, {p.rpm:g} rpm", fontsize=8)
            if col == 0:
                ax.set_ylabel("level + floor [mm/s]", fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False, fontsize=8)
    fig.suptitle(f"Engine {outcome.engine}: synchronous level overall, per 45° sector "
                 "(s0-s15) and per order band (right of the line)", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.06, 1.0, 0.95))
    fig.savefig(Path(path), format="png", dpi=DPI, metadata={"Software": None},
                facecolor="white")


def write_calibration(directory: str | Path, outcome: Any) -> None:
    """Write every file of ``calibrate`` into ``directory`` (a staging folder)."""
    directory = Path(directory)
    params = parameter_table(outcome)
    fit = fit_table(outcome)
    with atomic_file(directory / "engine.toml") as fh:
        fh.write(outcome.config_text)
    with atomic_file(directory / "calibration.csv") as fh:
        params.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
    with atomic_file(directory / "fit.csv") as fh:
        fit.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
    with atomic_file(directory / "calibration.md") as fh:
        fh.write(calibration_markdown(outcome, params, fit))
    plot_levels(directory / "levels.png", outcome)
