"""Statistics of the docking study (paper section V-B), from a trials table to summary.json.

Modules, each with one job and the maths and choices in its docstring:

- :mod:`~experiments.analysis.stats.schema`: the trials table (columns, validation), method labels, orders,
  splitting a table by condition;
- :mod:`~experiments.analysis.stats.descriptive`: success rates with Wilson intervals, error summaries,
  accuracy, timing, error reduction;
- :mod:`~experiments.analysis.stats.inference`: the paper's analysis: Shapiro-Wilk, Levene, the type III
  two-way ANOVA, simple main effects, Holm-adjusted pairwise tests;
- :mod:`~experiments.analysis.stats.robust`: Welch, Mann-Whitney / Kruskal-Wallis, the aligned rank transform
  ANOVA, and the verdict on which result to read when the ANOVA's assumptions fail;
- :mod:`~experiments.analysis.stats.presentation`: number, p and name formats, ours beside the paper (what the
  CLI and the report print).

No NaN is ever presented as a result: a statistic that cannot be computed is ``None`` with a
``reason`` next to it, and :func:`summarize` returns plain Python types (``json.dumps`` with
``allow_nan=False`` accepts it).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from experiments.analysis import paper_reference
from experiments.analysis.stats.descriptive import (
    CI_LEVEL,
    CI_METHOD,
    accuracy,
    error_reduction,
    error_summary,
    success_counts,
    success_rate,
    success_rate_ci,
    timing,
    wilson_interval,
)
from experiments.analysis.stats.inference import (
    ALPHA,
    ANOVA_TYP,
    LEVENE_CENTER,
    P_ADJUST,
    anova_from_design,
    assumption_checks,
    assumptions_from_design,
    design,
    holm,
    levene,
    shapiro,
    simple_from_design,
    simple_main_effects,
    stars,
    two_way_anova,
)
from experiments.analysis.stats.presentation import (
    comparison_rows,
    display_name,
    error_label,
    error_unit,
    format_comparison,
    format_number,
    format_p,
    format_pct,
    format_rate,
    format_test,
    pairwise_table,
    summary_notes,
    verdict_line,
)
from experiments.analysis.stats.robust import (
    aligned_responses,
    art_anova,
    rank_test,
    robust_from_design,
    verdict,
    welch_test,
)
from experiments.analysis.stats.schema import (
    ERROR_COLUMNS,
    REQUIRED_COLUMNS,
    analysis_frame,
    default_anova_methods,
    find_label,
    jsonable,
    method_labels,
    ordered_methods,
    ordered_scenarios,
    split_conditions,
    validate_trials,
)
from experiments.runner.files import write_atomic

CHOICES: dict[str, Any] = {
    "anova": f"statsmodels ols + anova_lm(typ={ANOVA_TYP}), sum-to-zero coding, method x scenario with "
             "interaction, between-subjects; types I/II/III agree for a balanced design",
    "levene_center": LEVENE_CENTER,
    "simple_effects_error_term": "pooled MSE of the full model",
    "p_adjust": "Holm step-down (the values of statsmodels multipletests(method='holm')); the paper used Shaffer's "
                "modified sequentially rejective Bonferroni, not available in statsmodels, which Holm bounds "
                "conservatively",
    "p_adjust_family": "pairs within one level of the other factor",
    "error_reduction": "1 - mean|err_GR| / mean|err_CL| per scenario, averaged over scenarios; overall = "
                       "mean over the three error types",
    "errors_include_failed_trials": True,
    "success_rate_ci": f"{CI_METHOD} score interval, level {CI_LEVEL:g} (statsmodels proportion_confint)",
    "robust_tests": "per level of the other factor: Welch t-test (2 groups) or Welch ANOVA (more), and "
                    "Mann-Whitney U (2 groups) or Kruskal-Wallis H (more), unadjusted; factorial: aligned rank "
                    "transform ANOVA (Wobbrock et al. 2011), type III on the aligned ranks",
    "verdict": f"the ANOVA's assumptions count as violated when Levene or Shapiro-Wilk on the residuals gives "
               f"p <= {ALPHA:g}; then read the ART ANOVA and, per level, the rank test (normality rejected) "
               "or else Welch's test",
}


def summarize(trials: pd.DataFrame, *, method: str = "gr", baseline: str = "cl",
              anova_methods: Sequence[str] | None = None, absolute: bool = False) -> dict[str, Any]:
    """Everything for ``summary.json``, as plain JSON types.

    Keys: ``n_trials``, ``methods``, ``scenarios``, ``success_rate`` ``{method: {scenario: float}}``,
    ``success_counts``, ``success_rate_ci`` (Wilson 95 % intervals), ``errors``, ``accuracy``,
    ``timing``, ``error_reduction``; per error type (``{error: ...}``): ``assumptions``, ``anova``,
    ``simple_effects``, ``robust`` (ART ANOVA, Welch and rank tests per level)
    and ``verdict`` (:func:`verdict`: do the ANOVA's assumptions hold, and which result to read);
    ``choices`` (the methods used) and ``paper`` (:func:`experiments.analysis.paper_reference.as_dict`).

    The ANOVA family is ``anova_methods``, by default ``method`` and ``baseline`` if both have trials,
    else every method. Trials of more than one ``variant`` (robustness families, sensitivity
    settings) are pooled over what the variants change, so a method x scenario test on them means
    nothing: the test sections stay empty and ``pooled_tests_skipped`` says why.
    ``absolute=True`` runs the assumption checks and the tests on |error| instead of
    the signed error (the paper's analysis, and the default, uses the signed error).
    """
    df = analysis_frame(trials)
    out: dict[str, Any] = {
        "n_trials": int(len(df)),
        "methods": ordered_methods(df["method"]),
        "scenarios": ordered_scenarios(df["scenario"]),
        "success_rate": success_rate(df),
        "success_counts": success_counts(df),
        "success_rate_ci": success_rate_ci(df),
        "errors": error_summary(df),
        "accuracy": accuracy(df),
        "timing": timing(df),
        "error_reduction": error_reduction(df, method=method, baseline=baseline),
        "assumptions": {}, "anova": {}, "simple_effects": {}, "robust": {}, "verdict": {},
    }
    if "controller" in df.columns:
        out["controllers"] = sorted(df["controller"].unique().tolist())
    if anova_methods is None:
        labs = out["methods"]
        m_lab, b_lab = find_label(labs, method), find_label(labs, baseline)
        if m_lab is not None and b_lab is not None and m_lab != b_lab:
            anova_methods = [m_lab, b_lab]  # the compared pair (GR vs CL for the paper)
    variants = sorted(set(df["variant"].dropna().astype(str)) - {""}) if "variant" in df.columns else []
    if len(variants) > 1:
        out["pooled_tests_skipped"] = (f"the trials mix {len(variants)} variants ({', '.join(variants[:4])}"
                                       f"{', ...' if len(variants) > 4 else ''}): no pooled method x scenario tests")
    for err in ERROR_COLUMNS if len(variants) <= 1 else ():
        d = design(df, err, anova_methods, absolute)
        entries = {"assumptions": assumptions_from_design(d), "anova": anova_from_design(d, err),
                   "simple_effects": simple_from_design(d, err),
                   "robust": robust_from_design(d, err)}
        entries["verdict"] = verdict(entries["assumptions"], entries["anova"], entries["simple_effects"],
                                     entries["robust"])
        for key, value in entries.items():
            out[key][err] = value
    out["choices"] = {**CHOICES, "anova_response": "absolute error" if absolute else "signed error"}
    out["paper"] = paper_reference.as_dict()
    return jsonable(out)


def write_summary_json(summary: dict[str, Any], path: str | Path) -> Path:
    """Write ``summary`` as strict JSON (no NaN) atomically; returns the path."""
    text = json.dumps(jsonable(summary), indent=2, allow_nan=False)
    return write_atomic(path, text + "\n")


__all__ = ["ALPHA", "ANOVA_TYP", "CHOICES", "CI_LEVEL", "CI_METHOD", "ERROR_COLUMNS", "LEVENE_CENTER", "P_ADJUST",
           "REQUIRED_COLUMNS", "accuracy", "aligned_responses", "analysis_frame", "art_anova", "assumption_checks",
           "comparison_rows", "default_anova_methods", "display_name", "error_label", "error_reduction",
           "error_summary", "error_unit", "format_comparison", "format_number", "format_p", "format_pct",
           "format_rate", "format_test", "holm", "levene", "method_labels", "ordered_methods", "ordered_scenarios",
           "pairwise_table", "rank_test", "shapiro", "simple_main_effects", "split_conditions",
           "stars", "success_counts", "success_rate", "success_rate_ci", "summarize", "summary_notes", "timing",
           "two_way_anova", "validate_trials", "verdict", "verdict_line", "welch_test", "wilson_interval",
           "write_summary_json"]
