"""The sensitivity study (``cartdock sensitivity``): which assumption decides the paper's GR/CL results.

Every setting of `experiments.studies.sensitivity.axes` (each assumption alone around the defaults, then
the joint grid of the two strongest) on the paper protocol, for `LOCALIZERS` x `CONTROLLERS`
(method labels ``localizer/controller``: ``gr/pid``, ``gr/pid+ekf``, ...). Per setting and method
(`sensitivity_table`): n trials, docked k, the success rate k/n with its Wilson 95 % interval,
and the largest and mean |x|, |y|, |yaw| at the stop over the docked trials. Per setting,
`experiments.analysis.claims` checks the paper's published numbers; the settings where all of them
hold at once form the *paper region*.

Writes ``sensitivity.csv`` and ``sensitivity.md`` (the table), ``sensitivity.json`` (settings,
claims per setting, the region, timing), ``figures/sensitivity_*.png`` and the report, beside the
usual trials files.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from experiments.analysis import paper_reference
from experiments.analysis.claims import CLAIMS, claims
from experiments.analysis.outcomes import OUTCOME_COLUMNS, outcome_table
from experiments.runner.files import write_atomic, write_json
from experiments.runner.outputs import TRIALS_CSV
from experiments.studies.sensitivity import SENSITIVITY_CSV, SENSITIVITY_JSON, SENSITIVITY_MD
from experiments.studies.sensitivity.axes import AXES, CONTROLLERS, GRID_AXES, LOCALIZERS, Setting, setting_key

#: The (GR method, CL method) pairs the paper's claims are checked for; the paper's robot ran PID on
#: raw estimates, so the first two are its system; the EKF pairs ask whether a filter closes the gap.
PAIRINGS: tuple[tuple[str, str], ...] = (("gr/pid", "cl/pid"), ("gr_faithful/pid", "cl/pid"),
                                         ("gr/pid+ekf", "cl/pid+ekf"), ("gr_faithful/pid+ekf", "cl/pid+ekf"))
METHODS = tuple(f"{loc}/{ctrl}" for loc in LOCALIZERS for ctrl in CONTROLLERS)
TABLE_KEYS = ["setting", "method", "localizer", "controller"]


def moved_axes(s: Setting) -> list[str]:
    """The axes a setting moves away from their defaults (none for the default setting)."""
    return [a for a, v in s.values if v != AXES[a].default]


def label_settings(trials: pd.DataFrame, settings: Sequence[Setting]) -> pd.DataFrame:
    """``trials`` with a ``setting`` column (the setting's name) and a ``method`` column; rows of no
    setting in ``settings`` are dropped."""
    names = {s.key: s.name for s in settings}
    keys = [setting_key(v, p, d) for v, p, d in zip(trials["variant"].fillna(""), trials["profile"],
                                                    trials["deskew"].astype(bool), strict=True)]
    out = trials.assign(setting=[names.get(k) for k in keys],
                        method=trials["localizer"] + "/" + trials["controller"])
    return out[out["setting"].notna()].reset_index(drop=True)


def sensitivity_table(trials: pd.DataFrame, settings: Sequence[Setting]) -> pd.DataFrame:
    """One row per (setting, method) in ``settings`` and `METHODS` order: `experiments.analysis.outcomes` measures."""
    table = outcome_table(label_settings(trials, settings), TABLE_KEYS)
    setting_rank = {s.name: k for k, s in enumerate(settings)}
    method_rank = {m: k for k, m in enumerate(METHODS)}
    order = table["setting"].map(setting_rank) * len(METHODS) + table["method"].map(
        lambda m: method_rank.get(m, len(METHODS)))
    return table.iloc[order.argsort(kind="stable")].reset_index(drop=True)


def claims_table(trials: pd.DataFrame, settings: Sequence[Setting]) -> pd.DataFrame:
    """One row per (setting, pairing of `PAIRINGS`): the verdicts of `experiments.analysis.claims.claims`."""
    labelled = label_settings(trials, settings)
    rows = []
    for s in settings:
        part = labelled[labelled["setting"] == s.name]
        for gr, cl in PAIRINGS:
            rows.append({"setting": s.name, "gr": gr, "cl": cl, **claims(part, gr, cl)})
    return pd.DataFrame(rows)


def paper_region(claims_rows: pd.DataFrame) -> dict[str, list[str]]:
    """``{"GR/CL pairing": [settings where every claim holds]}``, per pairing of `PAIRINGS`."""
    return {f"{gr} with {cl}": claims_rows[(claims_rows["gr"] == gr) & (claims_rows["all"] == True)]  # noqa: E712
            ["setting"].tolist() for gr, cl in PAIRINGS}


def _number(value: float, digits: int) -> str:
    return "-" if pd.isna(value) else f"{value:.{digits}f}"


def format_sensitivity_table(table: pd.DataFrame) -> str:
    """The table in Markdown: docked/n with the Wilson interval, max and mean |x|, |y|, |yaw|."""
    lines = ["| setting | method | docked | success % (95 % CI) | max / mean \\|x\\| mm | max / mean \\|y\\| mm "
             "| max / mean \\|yaw\\| deg |", "|---|---|---|---|---|---|---|"]
    for r in table.itertuples():
        lines.append(f"| {r.setting} | {r.method} | {r.docked}/{r.n} | {r.success_pct:.0f} "
                     f"({r.success_low_pct:.0f}-{r.success_high_pct:.0f}) | "
                     f"{_number(r.max_abs_x_mm, 1)} / {_number(r.mean_abs_x_mm, 1)} | "
                     f"{_number(r.max_abs_y_mm, 2)} / {_number(r.mean_abs_y_mm, 2)} | "
                     f"{_number(r.max_abs_yaw_deg, 2)} / {_number(r.mean_abs_yaw_deg, 2)} |")
    return "\n".join(lines) + "\n"


def format_success_grid(table: pd.DataFrame) -> str:
    """Docked / trials per setting (rows) and method (columns), as plain text."""
    grid = table.assign(cell=table["docked"].astype(str) + "/" + table["n"].astype(str)).pivot(
        index="setting", columns="method", values="cell")
    settings = list(dict.fromkeys(table["setting"]))
    return grid.loc[settings, list(dict.fromkeys(table["method"]))].rename_axis(None, axis=1).to_string()


def _verdict(value) -> str:
    return "?" if value is None or pd.isna(value) else "yes" if value else "no"


def format_claims_table(claims_rows: pd.DataFrame) -> str:
    """The paper's claims per setting and pairing in Markdown (yes / no / ?: no trials)."""
    header = "| setting | GR method | CL method | " + " | ".join(CLAIMS.values()) + " | CL SC docked | all |"
    lines = [header, "|" + "---|" * (len(CLAIMS) + 5)]
    for r in claims_rows.to_dict("records"):
        lines.append(f"| {r['setting']} | {r['gr']} | {r['cl']} | " + " | ".join(_verdict(r[k]) for k in CLAIMS)
                     + f" | {r['cl_sc_docked']}/{r['cl_sc_n']} | {_verdict(r['all'])} |")
    return "\n".join(lines) + "\n"


def sensitivity_summary(table: pd.DataFrame, claims_rows: pd.DataFrame, settings: Sequence[Setting],
                        timing: dict) -> dict:
    """What sensitivity.json holds: the settings (axes moved and their values), the per-setting
    success of every method, the claims, the paper region and the study's timing."""
    per_setting = {s.name: {"moved": {a: s.value(a) for a in moved_axes(s)}} for s in settings}
    for r in table.to_dict("records"):
        per_setting[r["setting"]].setdefault("methods", {})[r["method"]] = {
            k: (None if isinstance(r[k], float) and pd.isna(r[k]) else r[k]) for k in OUTCOME_COLUMNS}
    claims_out = [{k: (None if isinstance(v, float) and pd.isna(v) else v) for k, v in r.items()}
                  for r in claims_rows.to_dict("records")]
    return {"axes": {a.name: {"label": a.label, "default": a.default, "values": list(a.values)} for a in AXES.values()},
            "grid_axes": list(GRID_AXES), "methods": list(METHODS), "pairings": [list(p) for p in PAIRINGS],
            "claims": dict(CLAIMS),
            "paper": {"success_rate": paper_reference.SUCCESS_RATE, "accuracy_gr": paper_reference.ACCURACY_GR},
            "settings": per_setting, "claims_per_setting": claims_out, "paper_region": paper_region(claims_rows),
            **timing}


def write_sensitivity(out: str | os.PathLike[str], settings: Sequence[Setting], timing: dict) -> dict:
    """sensitivity.csv, .md, .json and figures/sensitivity_*.png from ``out``'s trials; returns the summary."""
    from experiments.studies.sensitivity.figures import plot_sensitivity

    out = Path(out)
    trials = pd.read_csv(out / TRIALS_CSV)
    table, claims_rows = sensitivity_table(trials, settings), claims_table(trials, settings)
    write_atomic(out / SENSITIVITY_CSV, table.to_csv(index=False, float_format="%.6g"))
    write_atomic(out / SENSITIVITY_MD, "## Success and stop errors per setting and method\n\n"
                 + format_sensitivity_table(table) + "\n## The paper's claims per setting\n\n"
                 + format_claims_table(claims_rows))
    summary = sensitivity_summary(table, claims_rows, settings, timing)
    write_json(out / SENSITIVITY_JSON, summary)
    plot_sensitivity(table, claims_rows, settings, out / "figures")
    return {**summary, "table": table.to_dict("records")}


def report_section(doc, results: Path) -> None:
    """The section of the study: its figures, the paper region and the claims table."""
    import json

    from experiments.analysis import stats
    from experiments.reporting.report import condition_figures
    from experiments.studies.sensitivity.figures import CAPTIONS

    summary = json.loads((results / SENSITIVITY_JSON).read_text())
    doc.h(2, "Sensitivity: where the paper's claims hold")
    doc.p("Each sensor, geometry and timing assumption moved alone around CartDock's defaults (and two jointly), "
          "on the paper protocol, for every method; no algorithm parameter moves. The paper region of a pairing "
          "is the set of settings where all four of the paper's claims hold at once.")
    doc.ul([f"{pairing}: {', '.join(names) if names else 'nowhere'}"
            for pairing, names in summary["paper_region"].items()])
    condition_figures(doc, results / "figures", {}, "", captions=CAPTIONS)
    table = pd.read_csv(results / SENSITIVITY_CSV)
    doc.table(["setting", "method", "docked / trials", "success % (Wilson 95 %)", "max |x| mm", "max |y| mm",
               "max |yaw| deg"],
              [[r.setting, r.method, f"{r.docked}/{r.n}",
                f"{r.success_pct:.0f} ({r.success_low_pct:.0f}-{r.success_high_pct:.0f})",
                *(stats.format_number(None if pd.isna(v) else v, d) for v, d in
                  ((r.max_abs_x_mm, 1), (r.max_abs_y_mm, 2), (r.max_abs_yaw_deg, 2)))]
               for r in table.itertuples()])
