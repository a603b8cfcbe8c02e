"""What the CLI and the report print of a summary: number and p formats, method names, ours beside the paper.

One formatter per kind of value, so the same number reads the same everywhere:

- :func:`format_number`: fixed decimals with thousands separators (``-1,109.53``); units go into the
  column headers or the row labels, never into the numbers.
- :func:`format_p`: three decimals from 0.001 up (``0.043``), two significant digits in scientific
  notation below (``8.2e-21``), followed by the stars of Fig. 11.
- :func:`format_pct`: a fraction as a percentage with fixed decimals (``88.3 %``).
- :func:`display_name`: one name per method (``GR``, ``CL``, ``GR with PID+EKF``).

Everything here reads the plain dict of :func:`experiments.analysis.stats.summarize` (or summary.json) only.
"""

from __future__ import annotations

from typing import Any

from experiments.analysis import paper_reference
from experiments.analysis.stats.inference import stars
from experiments.analysis.stats.schema import ERROR_COLUMNS, find_label

#: Display names of localizers; a label "localizer/controller" reads "<localizer> with <CONTROLLER>".
LOCALIZER_NAMES = {"gr": "GR", "cl": "CL", "gr_faithful": "GR (as published)", "oracle": "oracle"}


def display_name(label: str) -> str:
    """The one name a method label is shown by: "gr" -> "GR", "gr/pid+ekf" -> "GR with PID+EKF"."""
    loc, _, ctrl = str(label).partition("/")
    name = LOCALIZER_NAMES.get(loc.lower(), loc)
    return f"{name} with {ctrl.upper()}" if ctrl else name


def format_number(x: float | None, decimals: int = 2) -> str:
    """``x`` with ``decimals`` fixed decimals and thousands separators; "-" for None."""
    if x is None:
        return "-"
    text = f"{x:,.{decimals}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.,") else text  # no "-0.00"


def format_pct(x: float | None, decimals: int = 1) -> str:
    """A fraction as a percentage, ``0.883`` -> ``"88.3 %"``; "-" for None."""
    return "-" if x is None else f"{100.0 * x:.{decimals}f} %"


def format_p(p: float | None, with_stars: bool = True) -> str:
    """A p-value and its stars, ``"0.043 *"`` or ``"8.2e-21 ****"``; "-" for None."""
    if p is None:
        return "-"
    text = f"{p:.3f}" if p >= 1e-3 else f"{p:.1e}"
    return f"{text} {stars(p)}" if with_stars else text


def format_rate(cell: dict[str, Any], ci: dict[str, Any] | None = None) -> str:
    """A success rate ``{"success", "n"}`` as ``"100 % (9/9)"``, with its 95 % interval if ``ci`` is given."""
    text = f"{format_pct(cell['success'] / cell['n'], 0)} ({cell['success']}/{cell['n']})"
    if ci is not None:
        text += f", 95 % CI {100 * ci['low']:.0f}-{100 * ci['high']:.0f} %"
    return text


def format_test(res: dict[str, Any]) -> str:
    """A test result of :mod:`experiments.analysis.stats.robust` as ``"U = 40.0, p = 0.995 ns"``."""
    if res.get("p") is None:
        return f"- ({res.get('reason', 'undefined')})"
    symbol = {"Welch t-test": "t", "Welch ANOVA": "F", "Mann-Whitney U": "U", "Kruskal-Wallis H": "H"}.get(
        res.get("test", ""), "statistic")
    df = res.get("df")
    dfs = "" if not df else "(" + ", ".join(format_number(x, 0 if float(x).is_integer() else 1) for x in df) + ")"
    return f"{symbol}{dfs} = {format_number(res['statistic'])}, p = {format_p(res['p'])}"


def error_label(err: str) -> str:
    """``"y_err_mm"`` -> ``"y_err [mm]"``."""
    return paper_reference.ERROR_LABELS.get(err, err)


def short_error(err: str) -> str:
    """``"y_err_mm"`` -> ``"y_err"``."""
    return error_label(err).split(" ")[0]


def error_unit(err: str) -> str:
    """``"y_err_mm"`` -> ``"mm"``, ``"yaw_err_deg"`` -> ``"deg"``."""
    label = error_label(err)
    return label[label.index("[") + 1:label.index("]")] if "[" in label else err.rsplit("_", 1)[-1]


def pairwise_table(simple: dict[str, Any]) -> list[dict[str, Any]]:
    """Flatten the pairwise results of :func:`experiments.analysis.stats.simple_main_effects` into rows with a
    ``family`` field."""
    rows: list[dict[str, Any]] = []
    for fam, key in (("method_within_scenario", "scenario"), ("scenario_within_method", "method")):
        for lev, entry in simple.get(fam, {}).items():
            for pr in entry.get("pairwise", []):
                rows.append({"family": fam, key: lev, **pr})
    return rows


def _f_text(row: dict[str, Any] | None, df_resid: Any, why: str) -> str:
    if row is None or row.get("F") is None:
        return f"- ({why})"
    return f"F({row['df']:.0f}, {df_resid:.0f}) = {format_number(row['F'])}, p = {format_p(row['p'])}"


def _verdict_text(v: dict[str, Any]) -> str:
    """``"violated: Levene p = 1.6e-13, Shapiro-Wilk p = 5.7e-14"`` (or "hold", "not testable")."""
    short = {"levene": "Levene", "shapiro_residuals": "Shapiro-Wilk"}
    found = ", ".join(f"{short[x['check']]} p = {format_p(x['p'], with_stars=False)}" for x in v["violations"])
    return f"{v['assumptions']}: {found}" if found else v["assumptions"]


def verdict_line(v: dict[str, Any]) -> str:
    """One line of a :func:`experiments.analysis.stats.verdict`: the assumptions and the result to read."""
    read = v.get("read") or {}
    if v["assumptions"] != "violated" or not read:
        return v["message"]
    return (f"ANOVA assumptions {_verdict_text(v)}; read the ART ANOVA, and the "
            f"{read['method_within_scenario']['test']} (method within scenario) and "
            f"{read['scenario_within_method']['test']} (scenario within method) tests instead")


def comparison_rows(summary: dict[str, Any]) -> list[dict[str, str]]:
    """Rows ``{"section", "quantity", "ours", "paper"}`` of our results beside the published ones."""
    rows: list[dict[str, str]] = []

    def add(section: str, quantity: str, ours: str, theirs: str) -> None:
        rows.append({"section": section, "quantity": quantity, "ours": ours, "paper": theirs})

    methods = summary.get("methods", [])
    scen_all = list(dict.fromkeys([*paper_reference.SCENARIOS, *summary.get("scenarios", [])]))
    counts, cis = summary.get("success_counts", {}), summary.get("success_rate_ci", {})
    for m in list(dict.fromkeys([*(a.lower() for a in paper_reference.ALGORITHMS), *methods])):
        lab = find_label(methods, m) or m
        pname = paper_reference.paper_name(lab)
        published = paper_reference.SUCCESS_RATE[pname] if pname else {}
        for s in scen_all:
            c = counts.get(lab, {}).get(s)
            ours = "-" if c is None else format_rate(c, cis.get(lab, {}).get(s))
            theirs = format_pct(published[s], 0) if s in published else "-"
            if ours != "-" or theirs != "-":
                add("Success rate", f"{display_name(lab)} {s}", ours, theirs)

    er = summary.get("error_reduction", {})
    m_lab, b_lab = str(er.get("method", "gr")), str(er.get("baseline", "cl"))
    is_paper_pair = (m_lab.lower(), b_lab.lower()) == ("gr", "cl")
    sec = f"Error reduction {display_name(m_lab)} vs {display_name(b_lab)}"
    for err in ERROR_COLUMNS:
        e = er.get(err, {})
        ours = format_pct(e.get("mean_over_scenarios"))
        if e.get("pooled") is not None:
            ours += f" (pooled {format_pct(e.get('pooled'))})"
        add(sec, short_error(err), ours,
            format_pct(paper_reference.ERROR_REDUCTION[err]) if is_paper_pair else "- (paper: GR vs CL only)")
    ov = er.get("overall", {})
    add(sec, "overall", format_pct(ov.get("mean_over_scenarios")),
        format_pct(paper_reference.ERROR_REDUCTION["overall"]) if is_paper_pair else "-")

    gr = find_label(methods, "gr")
    acc = summary.get("accuracy", {}).get(gr, {}).get("all", {}) if gr else {}
    pos, yaw = acc.get("max_abs_position_mm"), acc.get("max_abs_yaw_err_deg")
    add("Accuracy GR (max |error|)", "position", "-" if pos is None else f"+-{format_number(pos)} mm",
        f"+-{paper_reference.ACCURACY_GR['position_mm']:.2f} mm")
    add("Accuracy GR (max |error|)", "yaw", "-" if yaw is None else f"+-{format_number(yaw)} deg",
        f"+-{paper_reference.ACCURACY_GR['yaw_deg']:.2f} deg")

    tim = summary.get("timing", {})
    for a in paper_reference.ALGORITHMS:
        lab = find_label(methods, a)
        t = tim.get(lab, {}).get("median_ms") if lab else None
        add("Time per step (ours: localizer only)", a, "-" if t is None else f"{format_number(t, 1)} ms",
            f"{paper_reference.TIMING_MS[a]:.1f} ms")

    for err in ERROR_COLUMNS:
        v = summary.get("verdict", {}).get(err)
        if v is None:
            continue
        add("ANOVA assumptions (Shapiro-Wilk, Levene)", short_error(err), _verdict_text(v), "confirmed (p > 0.05)")

    for err in ERROR_COLUMNS:
        an = summary.get("anova", {}).get(err, {})
        inter = next((r for r in an.get("table", []) if r["term"] == "method:scenario"), None)
        add("Two-way ANOVA: method x scenario interaction", short_error(err),
            _f_text(inter, an.get("df_resid", 0), an.get("reason") or an.get("design", "no two-way design")),
            f"p < {paper_reference.INTERACTION_P_BELOW[err]:g}")

    for err in ERROR_COLUMNS:
        art = summary.get("robust", {}).get(err, {}).get("art_anova")
        if art is None:
            continue
        inter = next((r for r in art.get("table", []) if r["term"] == "method:scenario"), None)
        add("ART ANOVA (rank-based): method x scenario interaction", short_error(err),
            _f_text(inter, (inter or {}).get("df_resid"),
                    art.get("reason") or (inter or {}).get("reason") or "no two-way design"),
            f"p < {paper_reference.INTERACTION_P_BELOW[err]:g} (ANOVA)")

    for err in ERROR_COLUMNS:
        se = summary.get("simple_effects", {}).get(err, {})
        pub = paper_reference.SIMPLE_EFFECT_ALGORITHM[err]
        for s in scen_all:
            ent = se.get("method_within_scenario", {}).get(s)
            if ent is None and s not in paper_reference.SCENARIOS:
                continue
            theirs = f"p < {pub['p_below']:g}" if s in pub["significant_in"] else "not significant"
            add("Simple main effect of the method within scenario", f"{short_error(err)} {s}",
                "-" if ent is None else f"p = {format_p(ent.get('p'))}", theirs)

    for err in ERROR_COLUMNS:
        v = summary.get("verdict", {}).get(err) or {}
        read = (v.get("read") or {}).get("method_within_scenario", {})
        if read.get("key") not in ("welch", "rank"):
            continue
        pub = paper_reference.SIMPLE_EFFECT_ALGORITHM[err]
        for s, ent in summary.get("robust", {}).get(err, {}).get("method_within_scenario", {}).items():
            res = ent[read["key"]]
            add(f"Robust test of the method within scenario ({read['test']})", f"{short_error(err)} {s}",
                "-" if res.get("p") is None else f"p = {format_p(res['p'])}",
                f"p < {pub['p_below']:g} (ANOVA)" if s in pub["significant_in"] else "not significant (ANOVA)")

    for err in ERROR_COLUMNS:
        se = summary.get("simple_effects", {}).get(err, {})
        for s in scen_all:
            ent = se.get("method_within_scenario", {}).get(s)
            pw = next((pr for pr in (ent or {}).get("pairwise", [])
                       if {pr["a"].lower(), pr["b"].lower()} == {"gr", "cl"}), None)
            if pw is None and s not in paper_reference.SCENARIOS:
                continue
            theirs = "significant" if s in paper_reference.PAIRWISE_ALGORITHM[err] else "not significant"
            add("Pairwise GR vs CL (ours Holm, paper Shaffer)", f"{short_error(err)} {s}",
                "-" if pw is None else f"p = {format_p(pw.get('p_adj'))}", theirs)

    for err in ERROR_COLUMNS:
        se = summary.get("simple_effects", {}).get(err, {})
        pub_s = paper_reference.SIMPLE_EFFECT_SCENARIO[err]
        for a in paper_reference.ALGORITHMS:
            lab = find_label(methods, a)
            ent = se.get("scenario_within_method", {}).get(lab) if lab else None
            add("Simple main effect of the scenario within method", f"{short_error(err)} {a}",
                "-" if ent is None else f"p = {format_p(ent.get('p'))}",
                f"p < {pub_s['p_below']:g}" if a in pub_s["significant_in"] else "not significant")
    return rows


def summary_notes(summary: dict[str, Any]) -> list[str]:
    """Per error type: which result to read (the verdict), then the ANOVA's notes and skip reasons."""
    notes = []
    for err in ERROR_COLUMNS:
        v = summary.get("verdict", {}).get(err)
        if v is not None:
            notes.append(f"{short_error(err)}: {verdict_line(v)}")
        an = summary.get("anova", {}).get(err, {})
        notes += [f"{short_error(err)}: {n}" for n in an.get("notes", [])]
        if an.get("skipped"):
            notes.append(f"{short_error(err)}: ANOVA skipped: {an.get('reason')}")
    return notes


def format_comparison(summary: dict[str, Any]) -> str:
    """A plain-text table of our results beside the paper's, grouped by section, then the notes."""
    rows = comparison_rows(summary)
    wq = max([len(r["quantity"]) for r in rows] + [8])
    wo = max([len(r["ours"]) for r in rows] + [4])
    lines: list[str] = []
    section = None
    for r in rows:
        if r["section"] != section:
            section = r["section"]
            if lines:
                lines.append("")
            lines.append(section)
            lines.append(f"  {'':<{wq}}  {'ours':<{wo}}  paper")
        lines.append(f"  {r['quantity']:<{wq}}  {r['ours']:<{wo}}  {r['paper']}")
    notes = summary_notes(summary)
    if notes:
        lines += ["", "Notes", *(f"  {n}" for n in notes)]
    return "\n".join(lines) + "\n"
