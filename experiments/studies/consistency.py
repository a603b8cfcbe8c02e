"""Whether GR's covariances tell the truth under each realism effect: its estimates' NEES, per
profile variant, prior arm and evidence (`consistency_table`, `plot_consistency`).

Each trial of the realism study keeps, per evidence class of GR's estimates (``legs``: the legs'
front faces fixed the along-rail position; ``far_ends``: the rails' far ends did, once the lidars
are past the mouth), how many it delivered, their mean NEES e^T Sigma^-1 e against the truth at
their scan's stamp, and the lag-1 autocorrelation r1 of their along-rail errors
(`experiments.runner.trial`, ``scan_*`` columns). Sigma is GR's covariance as the agent receives
it: the fit's, the lidar's mount calibration (`localizers.gr.mount_covariance`) and a timed scan's
sweep (`dock_env.sweep_covariance`).

Per (variant, prior, evidence) over GR's trials (every controller: the estimates do not depend on
what drives the robot beyond where it goes): ``scans`` the estimates, ``nees_mean`` their mean NEES
(3 for honest covariances), ``r1`` the median over trials of r1, and the two-sided 95 % band of a
mean of chi-square(3) variables taken from n_eff = scans (1 - r1) / (1 + r1) independent ones,
[chi2.ppf(0.025, 3 n_eff), chi2.ppf(0.975, 3 n_eff)] / n_eff: correlated errors carry less
evidence than their count, and the autocorrelation of a sequence of AR(1) errors shrinks its
effective size so. ``verdict``: ``honest`` inside the band, ``over-confident`` above it (Sigma
too small), ``conservative`` below it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.ticker import FuncFormatter, NullFormatter
from scipy.stats import chi2

from experiments.reporting.figures import PAGE_WIDTH_IN, new_figure, save_figure
from experiments.studies.estimators import variant_key, variant_names

EVIDENCE = ("legs", "far_ends")
COLUMNS = ["variant", "prior", "evidence", "trials", "scans", "nees_mean", "r1", "band_low", "band_high", "verdict"]


def nees_band(scans: float, r1: float) -> tuple[float, float]:
    """The 95 % band of the mean NEES (3 dof) over ``scans`` estimates with lag-1 autocorrelation ``r1``
    (module docstring; r1 below 0 or NaN counts as 0: no credit for anticorrelation)."""
    r = 0.0 if not np.isfinite(r1) else min(max(r1, 0.0), 0.99)
    n_eff = max(scans * (1 - r) / (1 + r), 1.0)
    return float(chi2.ppf(0.025, 3 * n_eff) / n_eff), float(chi2.ppf(0.975, 3 * n_eff) / n_eff)


def consistency_table(trials: pd.DataFrame, localizer: str = "gr") -> pd.DataFrame:
    """`COLUMNS` for ``localizer``'s trials, the variants in `dock_env.realism.PROFILES` order (each
    de-skewed after its raw scans), prior-free first, legs before far ends; ValueError if the trials
    hold none of that localizer or predate the ``scan_*`` columns."""
    needed = [f"scan_{m}_{e}" for e in EVIDENCE for m in ("count", "nees_mean", "along_lag1")]
    missing = [c for c in needed if c not in trials.columns]
    if missing:
        raise ValueError(f"trials have no per-scan consistency columns ({', '.join(missing)}): re-run the study")
    rows = trials[trials["localizer"] == localizer]
    if rows.empty:
        raise ValueError(f"no {localizer!r} trials to check the covariances of")
    rows = rows.assign(variant=variant_names(rows), prior=rows["prior"].astype(bool))
    out = []
    for (variant, prior), group in rows.groupby(["variant", "prior"], sort=False):
        for evidence in EVIDENCE:
            count = pd.to_numeric(group[f"scan_count_{evidence}"], errors="coerce").fillna(0)
            mean = pd.to_numeric(group[f"scan_nees_mean_{evidence}"], errors="coerce")
            has = (count > 0) & mean.notna()
            scans = float(count[has].sum())
            if scans == 0:
                continue
            nees = float((count[has] * mean[has]).sum() / scans)
            r1 = float(pd.to_numeric(group[f"scan_along_lag1_{evidence}"], errors="coerce").median())
            low, high = nees_band(scans, r1)
            verdict = "honest" if low <= nees <= high else "over-confident" if nees > high else "conservative"
            out.append([variant, prior, evidence, int(has.sum()), int(scans), nees, r1, low, high, verdict])
    table = pd.DataFrame(out, columns=COLUMNS)
    order = {name: variant_key(name) for name in set(table["variant"])}
    return (table.assign(_v=table["variant"].map(order), _e=table["evidence"].map(EVIDENCE.index))
            .sort_values(["_v", "prior", "_e"], kind="stable")[COLUMNS].reset_index(drop=True))


def plot_consistency(table: pd.DataFrame, out_path: str | os.PathLike[str]) -> Path:
    """One panel per prior arm: each variant's mean NEES (log scale) for the legs and the far ends, with
    the 95 % band of its mean as a bar; the dashed line is 3, honest covariances."""
    if table.empty:
        raise ValueError("consistency table is empty")
    variants = list(dict.fromkeys(table["variant"]))
    priors = [p for p in (False, True) if p in set(table["prior"])]
    fig = new_figure(PAGE_WIDTH_IN, 2.4 * len(priors) + 0.9)
    axes = fig.subplots(len(priors), 1, squeeze=False)[:, 0]
    x0 = np.arange(len(variants))
    for ax, prior in zip(axes, priors, strict=True):
        sub = table[table["prior"] == prior].set_index(["variant", "evidence"])
        for k, evidence in enumerate(EVIDENCE):
            xs = x0 + (k - 0.5) * 0.3
            rows = [sub.loc[(v, evidence)] if (v, evidence) in sub.index else None for v in variants]
            nees = np.array([np.nan if r is None else r["nees_mean"] for r in rows])
            low = np.array([np.nan if r is None else r["band_low"] for r in rows])
            high = np.array([np.nan if r is None else r["band_high"] for r in rows])
            ax.vlines(xs, low, high, color=f"C{k}", lw=3, alpha=0.35)
            ax.plot(xs, nees, "o", ms=4, color=f"C{k}", label=evidence.replace("_", " "))
        ax.axhline(3.0, color="0.4", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_yticks([2, 3, 5, 10, 20, 50])
        ax.set_ylim(2, max(50.0, float(table["nees_mean"].max()) * 1.5))
        ax.set_ylabel(("with the prior" if prior else "prior-free") + "\nmean NEES of GR", fontsize=8)
        ax.set_xticks(x0, variants, rotation=30, ha="right", fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
    axes[0].legend(fontsize=7, loc="upper left")
    axes[0].set_title("GR's covariance per realism effect: mean NEES (dot), its 95 % band (bar), 3 (dashed)",
                      fontsize=8)
    return save_figure(fig, out_path)
