"""Do the paper's published numbers hold in a set of trials? One verdict per claim.

The paper's headline (`experiments.analysis.paper_reference`): GR docks in every trial (36 of 36) within
+-5.06 mm and +-1.11 deg, CL docks in 56 % of the SC trials (5 of 9) and in none of the SW, DC and
TW trials, and GR cuts the errors of CL by 74.6 % (y), 73.5 % (x) and 62.0 % (yaw). For one GR
method and one CL method (``localizer/controller`` labels) in a trials table of one setting, the
claims read:

=================== ======================================================================
claim               holds when
=================== ======================================================================
``gr_docks``        every trial of the GR method docked (the paper: 100 % in every scenario)
``gr_bound``        ... and over them max(|x|, |y|) <= 5.06 mm and max |yaw| <= 1.11 deg
``cl_sc``           the paper's 56 % lies in the Wilson 95 % interval of CL's SC rate k/n: with
                    n = 9, k from 3 to 7; `claims` also gives ``cl_sc_exact`` (k/n rounds to 56 %)
``cl_others``       CL docked in none of its SW, DC and TW trials
``error_reduction`` per error type, GR's reduction of CL's mean |error| (averaged over the
                    scenarios, `experiments.analysis.stats.error_reduction`), to 0.1 %, is at
                    least the paper's; the overall 70.0 % is their mean, so it follows
=================== ======================================================================

Rates of 100 % and 0 % are read as published, exactly: a Wilson interval of 35/36 or 1/27 excludes
them anyway, while a 56 % from 9 trials is itself uncertain, so CL's SC rate is compared through
the interval. The error reduction is read as a lower bound, like the accuracy: a GR that cuts CL's
errors by more than the paper's share bears the claim out. A method without trials in a scenario
leaves its claim unknown (``None``), never true; ``all`` (over the outcome claims of `CLAIMS`) is
False when any fails, else unknown when any is unknown.

`verdicts` words the same checks: per claim, ours (with n and, for rates, the Wilson interval),
the paper's, whether it holds and, where it does not, the reason read off the trials: which
scenario or error type misses, and how the undocked trials ended (``collided``, ``final_phase``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import pandas as pd

from experiments.analysis import paper_reference
from experiments.analysis.stats import error_reduction, format_number, format_pct, ordered_scenarios, wilson_interval

#: The outcome claims, checked per setting by the sensitivity study; ``all`` is over these.
CLAIMS: dict[str, str] = {
    "gr_docks": "GR docks in every trial",
    "gr_bound": (f"GR within +-{paper_reference.ACCURACY_GR['position_mm']} mm, "
                 f"+-{paper_reference.ACCURACY_GR['yaw_deg']} deg"),
    "cl_sc": f"CL {format_pct(paper_reference.SUCCESS_RATE['CL']['SC'], 0)} in SC (inside our Wilson 95 % interval)",
    "cl_others": "CL 0 % in SW, DC, TW",
}
#: Every claim `verdicts` words: the outcome claims and the error reduction.
VERDICT_CLAIMS: dict[str, str] = {**CLAIMS, "error_reduction": "GR cuts CL's errors by at least the paper's share"}
OTHER_SCENARIOS = tuple(s for s in paper_reference.SCENARIOS if s != "SC")
ERROR_NAMES = {"y_err_mm": "y", "x_err_mm": "x", "yaw_err_deg": "yaw"}
UNITS = {"y_err_mm": "mm", "x_err_mm": "mm", "yaw_err_deg": "deg"}
#: The paper's +- bound per error column.
BOUND = {"y_err_mm": paper_reference.ACCURACY_GR["position_mm"], "x_err_mm": paper_reference.ACCURACY_GR["position_mm"],
         "yaw_err_deg": paper_reference.ACCURACY_GR["yaw_deg"]}


def _method(trials: pd.DataFrame, label: str) -> pd.DataFrame:
    localizer, _, controller = label.partition("/")
    return trials[(trials["localizer"] == localizer) & (trials["controller"] == controller)]


def _reduction(g: pd.DataFrame, c: pd.DataFrame) -> dict[str, Any]:
    """`experiments.analysis.stats.error_reduction` of the GR rows ``g`` against the CL rows ``c``."""
    pair = pd.concat([g.assign(localizer="gr"), c.assign(localizer="cl")]).drop(columns="controller")
    return error_reduction(pair, method="gr", baseline="cl")


def _largest(rows: pd.DataFrame) -> dict[str, tuple[float, str]]:
    """Per error column, the largest |error| over ``rows`` and the scenario of that trial."""
    out = {}
    for column in paper_reference.ERROR_COLUMNS:
        values = rows[column].abs()
        at = values.idxmax()
        out[column] = (float(values[at]), str(rows.at[at, "scenario"]))
    return out


def _beyond_bound(g: pd.DataFrame) -> dict[str, tuple[float, str]]:
    """The error columns whose largest |error| over the GR rows ``g`` exceeds the paper's bound."""
    return {column: (value, scenario) for column, (value, scenario) in _largest(g).items() if value > BOUND[column]}


def _short_of_paper(red: dict[str, Any]) -> list[str]:
    """The error columns whose reduction in ``red`` (`experiments.analysis.stats.error_reduction`), to
    0.1 %, is below the paper's."""
    return [e for e in paper_reference.ERROR_COLUMNS
            if round(100 * red[e]["mean_over_scenarios"], 1) < round(100 * paper_reference.ERROR_REDUCTION[e], 1)]


def claims(trials: pd.DataFrame, gr: str = "gr/pid", cl: str = "cl/pid") -> dict[str, Any]:
    """``{claim: True | False | None, ..., "all": ..., "cl_sc_docked": k, "cl_sc_n": n, "cl_sc_exact": ...,
    "error_reduction": ...}`` for the trials of one setting (module docstring)."""
    g, c = _method(trials, gr), _method(trials, cl)
    out: dict[str, Any] = dict.fromkeys(VERDICT_CLAIMS)
    if len(g):
        out["gr_docks"] = bool(g["success"].astype(bool).all())
        out["gr_bound"] = out["gr_docks"] and not _beyond_bound(g)
    sc = c[c["scenario"] == "SC"]["success"].astype(bool)
    out["cl_sc_docked"], out["cl_sc_n"], out["cl_sc_exact"] = int(sc.sum()), len(sc), None
    if len(sc):
        low, high = wilson_interval(int(sc.sum()), len(sc))
        out["cl_sc"] = bool(low <= paper_reference.SUCCESS_RATE["CL"]["SC"] <= high)
        out["cl_sc_exact"] = round(100 * sc.mean()) == round(100 * paper_reference.SUCCESS_RATE["CL"]["SC"])
    others = c[c["scenario"].isin(OTHER_SCENARIOS)]
    if set(others["scenario"]) == set(OTHER_SCENARIOS):
        out["cl_others"] = not bool(others["success"].astype(bool).any())
    if len(g) and len(c):
        red = _reduction(g, c)
        if all(red[e]["mean_over_scenarios"] is not None for e in paper_reference.ERROR_COLUMNS):
            out["error_reduction"] = not _short_of_paper(red)
    outcome = [out[k] for k in CLAIMS]
    out["all"] = False if False in outcome else None if None in outcome else True
    return out


# ----------------------------------------------------------------------------------------------
# the claims in words
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Verdict:
    """One claim of the paper against our trials: ``claim`` (a key of `VERDICT_CLAIMS`), ``ours``
    and ``paper`` as text, whether it ``holds`` (None: not checkable on these trials) and, where
    it does not hold, the ``reason`` read off the trials."""

    claim: str
    ours: str
    paper: str
    holds: bool | None
    reason: str = ""

    def line(self) -> str:
        """``"<claim>: ours ...; paper ...; holds."``, or ``...; does not hold: <reason>.``"""
        state = {True: "holds", False: "does not hold", None: "not checked"}[self.holds]
        text = f"{VERDICT_CLAIMS[self.claim]}: ours {self.ours}; paper {self.paper}; {state}"
        return f"{text}: {self.reason}." if self.reason else f"{text}."


def _rate(k: int, n: int) -> str:
    """``"5/9 = 56 %, Wilson 95 % 27-81 %"``."""
    low, high = wilson_interval(k, n)
    return f"{k}/{n} = {100 * k / n:.0f} %, Wilson 95 % {100 * low:.0f}-{100 * high:.0f} %"


def _counts(rows: pd.DataFrame, scenarios: tuple[str, ...]) -> str:
    """``"SW 0/9, DC 0/9, TW 0/9"``: docked / trials per scenario that has trials."""
    parts = []
    for s in scenarios:
        cell = rows[rows["scenario"] == s]["success"].astype(bool)
        if len(cell):
            parts.append(f"{s} {int(cell.sum())}/{len(cell)}")
    return ", ".join(parts)


def _endings(rows: pd.DataFrame) -> str:
    """How the undocked trials of ``rows`` ended: ``"7 collided, 2 out of time in the approach"``."""
    failed = rows[~rows["success"].astype(bool)]
    if "collided" not in failed.columns or "final_phase" not in failed.columns:
        return f"{len(failed)} undocked"
    ends: Counter[str] = Counter()
    for collided, phase in zip(failed["collided"].astype(bool), failed["final_phase"].astype(str), strict=True):
        ends["collided" if collided else "stopped or left the area outside the tolerance" if phase == "failed"
             else f"out of time in the {phase.replace('_', ' ')} phase"] += 1
    return ", ".join(f"{n} {end}" for end, n in ends.most_common())


def _failures_by_scenario(rows: pd.DataFrame) -> str:
    """``"SW 2/9 undocked (2 collided); DC ..."`` over the scenarios with undocked trials."""
    parts = []
    for s in ordered_scenarios(rows["scenario"]):
        cell = rows[rows["scenario"] == s]
        failed = int((~cell["success"].astype(bool)).sum())
        if failed:
            parts.append(f"{s} {failed}/{len(cell)} undocked ({_endings(cell)})")
    return "; ".join(parts)


def _gr_docks(g: pd.DataFrame, holds: bool | None) -> Verdict:
    if holds is None:
        return Verdict("gr_docks", "no trials", "100 % in every scenario", None, "no GR trials")
    ours = f"{_rate(int(g['success'].astype(bool).sum()), len(g))} ({_counts(g, paper_reference.SCENARIOS)})"
    return Verdict("gr_docks", ours, "100 % in every scenario", holds, "" if holds else _failures_by_scenario(g))


def _gr_bound(g: pd.DataFrame, holds: bool | None) -> Verdict:
    bound = paper_reference.ACCURACY_GR
    theirs = f"+-{bound['position_mm']} mm, +-{bound['yaw_deg']} deg"
    if holds is None:
        return Verdict("gr_bound", "no trials", theirs, None, "no GR trials")
    largest = _largest(g)
    position = max(largest["x_err_mm"][0], largest["y_err_mm"][0])
    ours = (f"+-{format_number(position)} mm, +-{format_number(largest['yaw_err_deg'][0])} deg "
            f"(largest |error| over {len(g)} trials)")
    if holds:
        return Verdict("gr_bound", ours, theirs, True)
    over = [f"|{ERROR_NAMES[col]}| {format_number(v)} {UNITS[col]} in {s} > {BOUND[col]} {UNITS[col]}"
            for col, (v, s) in _beyond_bound(g).items()]
    undocked = int((~g["success"].astype(bool)).sum())
    reasons = ([f"{undocked} of {len(g)} trials undocked"] if undocked else []) + over
    return Verdict("gr_bound", ours, theirs, False, "; ".join(reasons))


def _cl_sc(c: pd.DataFrame, holds: bool | None) -> Verdict:
    target = paper_reference.SUCCESS_RATE["CL"]["SC"]
    cell = paper_reference.TRIALS_PER_CELL
    theirs = f"{format_pct(target, 0)} ({round(target * cell)}/{cell})"
    sc = c[c["scenario"] == "SC"]
    if holds is None:
        return Verdict("cl_sc", "no trials", theirs, None, "no CL trials in SC")
    k = int(sc["success"].astype(bool).sum())
    if holds:
        return Verdict("cl_sc", _rate(k, len(sc)), theirs, True)
    side = "above" if k / len(sc) > target else "below"
    reason = f"our interval lies {side} {format_pct(target, 0)}"
    if k < len(sc):
        reason += f"; the undocked: {_endings(sc)}"
    return Verdict("cl_sc", _rate(k, len(sc)), theirs, False, reason)


def _cl_others(c: pd.DataFrame, holds: bool | None) -> Verdict:
    others = c[c["scenario"].isin(OTHER_SCENARIOS)]
    theirs = "0 % in each of " + ", ".join(OTHER_SCENARIOS)
    if holds is None:
        missing = [s for s in OTHER_SCENARIOS if s not in set(others["scenario"])]
        return Verdict("cl_others", _counts(others, OTHER_SCENARIOS) or "no trials", theirs, None,
                       f"no CL trials in {', '.join(missing)}")
    ours = f"{_rate(int(others['success'].astype(bool).sum()), len(others))} ({_counts(others, OTHER_SCENARIOS)})"
    if holds:
        return Verdict("cl_others", ours, theirs, True)
    cells = {s: others[others["scenario"] == s]["success"].astype(bool) for s in OTHER_SCENARIOS}
    docked = [f"{s} {int(cell.sum())}/{len(cell)}" for s, cell in cells.items() if cell.any()]
    return Verdict("cl_others", ours, theirs, False, f"CL docks in {', '.join(docked)}")


def _error_reduction(g: pd.DataFrame, c: pd.DataFrame, holds: bool | None) -> Verdict:
    pub = paper_reference.ERROR_REDUCTION
    theirs = (f"overall {format_pct(pub['overall'])} ("
              + ", ".join(f"{ERROR_NAMES[e]} {format_pct(pub[e])}" for e in paper_reference.ERROR_COLUMNS) + ")")
    if holds is None:
        return Verdict("error_reduction", "not computed", theirs, None,
                       "no GR or no CL trials" if not (len(g) and len(c)) else "an error type has no reduction")
    red = _reduction(g, c)
    ours = (f"overall {format_pct(red['overall']['mean_over_scenarios'])} ("
            + ", ".join(f"{ERROR_NAMES[e]} {format_pct(red[e]['mean_over_scenarios'])}"
                        for e in paper_reference.ERROR_COLUMNS)
            + f"; mean over scenarios, {len(g)} GR and {len(c)} CL trials)")
    if holds:
        return Verdict("error_reduction", ours, theirs, True)
    short = []
    for e in _short_of_paper(red):
        per = {s: v for s, v in red[e]["per_scenario"].items() if v["reduction"] is not None}
        worst = min(per, key=lambda s: per[s]["reduction"])
        w, unit, name = per[worst], UNITS[e], ERROR_NAMES[e]
        short.append(f"{name} {format_pct(red[e]['mean_over_scenarios'])} < {format_pct(pub[e])}, least in {worst} "
                     f"({format_pct(w['reduction'])}: mean |{name}| GR {format_number(w['mean_abs_method'])} {unit}, "
                     f"CL {format_number(w['mean_abs_baseline'])} {unit})")
    return Verdict("error_reduction", ours, theirs, False, "; ".join(short))


def verdicts(trials: pd.DataFrame, gr: str = "gr/pid", cl: str = "cl/pid") -> list[Verdict]:
    """The claims of `claims`, in the order of `VERDICT_CLAIMS`, in words (module docstring)."""
    held = claims(trials, gr, cl)
    g, c = _method(trials, gr), _method(trials, cl)
    return [_gr_docks(g, held["gr_docks"]), _gr_bound(g, held["gr_bound"]), _cl_sc(c, held["cl_sc"]),
            _cl_others(c, held["cl_others"]), _error_reduction(g, c, held["error_reduction"])]
