"""One self-contained report of a results directory: ``DIR/report.html`` (and ``DIR/report.md``).

``write_report(DIR)`` reads

- ``DIR/summary.json`` and any ``DIR/summary_<condition>.json`` (written by the study, which chose
  the compared methods), or, if there is none, ``DIR/trials.csv``, from which the statistics are
  recomputed, one section per ``condition``;
- ``DIR/manifest.json`` if present (seeds, git commit, package versions);
- every ``DIR/figures/*.png`` (and ``DIR/figures_<condition>/*.png``), embedded in the HTML as
  base64 (the Markdown links to the files), each with a caption from :data:`FIGURE_CAPTIONS`.

and writes the HTML (and the Markdown beside it) atomically. A study on the paper's protocol opens
with the verdict on each of the paper's claims (`experiments.analysis.claims.verdicts`) over the
trials of that protocol in ``DIR/trials.csv``. Per condition: the headline table of
our results beside the paper's, which statistics to read (the ANOVA or, when its assumptions fail,
the robust tests), the figures, then the details: success rates with Wilson intervals, error
statistics, error reduction, assumption checks, the ANOVA, the robust tests, simple main effects,
pairwise comparisons and the per-scenario tests beside the paper. Then the paper's findings as
published and, last and collapsed, the run manifest. Numbers, p-values, percentages and method
names are formatted by :mod:`experiments.analysis.stats.presentation`, units stand in the headers.
"""

from __future__ import annotations

import base64
import html
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from experiments.analysis import paper_reference, stats
from experiments.analysis.claims import verdicts
from experiments.runner.files import write_atomic
from experiments.runner.outputs import TRIALS_CSV

REPORT_HTML = "report.html"
REPORT_MD = "report.md"

#: One sentence per figure file; ``{method}`` and ``{baseline}`` are filled in from the condition's summary.
FIGURE_CAPTIONS: dict[str, str] = {
    "success_rates.png": "Docking success rate per scenario and method with Wilson 95 % intervals; the paper's "
                         "rates as white diamonds (cf. paper Fig. 10(c)).",
    "error_boxplots.png": "Signed stop errors y, x and yaw per scenario, one row per method on its own scale, with "
                          "the tolerance and Holm-adjusted significance stars of the ANOVA's pairwise tests "
                          "(cf. paper Fig. 11(a-c)).",
    "error_reduction.png": "Error reduction of {method} relative to {baseline}, 1 - mean|e_{method}| / "
                           "mean|e_{baseline}|, per scenario and error type (cf. paper Fig. 11(d)).",
    "trajectories.png": "Robot trajectories in the stop frame from the start at +50 mm, +10 deg, one trial per "
                        "scenario and method (cf. paper Fig. 10(a, b)).",
    "paths_over_scene.png": "Top-down robot paths of every trial in the cart frame over each scenario's rails and "
                            "walls, with the robot's footprint at its end pose, the stop point and the pin.",
    "localization_error.png": "Localisation error |estimate - truth| in x, y and yaw against the distance to the "
                              "stop point, per method: median per 5 cm with the interquartile band.",
    "recognition.png": "What each localizer made of the first scan in every scenario, from the start at +50 mm, "
                       "+10 deg (cf. paper Figs. 12 and 13).",
    "envelope_success.png": "Docking envelope: success rate per start offset (y, yaw) cell, one row per "
                            "localizer/controller, pooled over scenarios and distances and per scenario; the "
                            "black box is the largest block of cells docking >= 95 %.",
    "envelope_distance.png": "Success rate against the start distance to the cart mouth per method, with Wilson "
                             "95 % intervals; the dotted line is 95 %.",
    "envelope_errors.png": "Median |x|, |y| and |yaw| stop errors per start offset cell and method, over the "
                           "trials that stopped without contact, coloured as a share of the tolerance (35 mm, "
                           "4 deg); grey cells had no such trial.",
    "filters.png": "Raw against EKF- and UKF-filtered estimates per localizer and condition: spread of y_err at "
                   "the stop, jitter of the estimate the controller acted on, and success rate.",
    "realism_success.png": "Success rate per realism profile (rows; -deskew: rotating scans de-skewed by "
                           "odometry) and controller (columns: PID on raw estimates and on each belief filter, "
                           "the faster PID, the graceful law, as run), one panel per localizer, on the paper "
                           "protocol.",
    "realism_errors.png": "Largest |x|, |y| and |yaw| at the stop over the docked trials per realism profile and "
                          "controller, one column per localizer, on a log colour scale up to the tolerance (grey: "
                          "no trial docked).",
}
#: Sections of :func:`experiments.analysis.stats.comparison_rows` shown in the headline table; the rest (tests per
#: scenario and method) come after the figures.
HEADLINE_SECTIONS = ("Success rate", "Error reduction", "Accuracy", "Time per step", "ANOVA assumptions",
                     "Two-way ANOVA", "ART ANOVA")
MANIFEST_VERSIONS = ("python", "cartdock", "numpy", "scipy", "statsmodels", "gymnasium", "pymunk", "torch")
#: The trials of the paper's protocol: these values of the trials columns (where the table has the column).
PAPER_PROTOCOL = {"condition": "paper", "profile": "ideal", "deskew": "False", "variant": "", "prior": "False"}


@dataclass
class Document:
    """A tiny document model rendered to both HTML and Markdown."""

    blocks: list[tuple[str, Any]] = field(default_factory=list)
    n_figures: int = 0
    figure_dirs: set[Path] = field(default_factory=set)  # the folders whose figures a section showed

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", (level, text)))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def caveat(self, text: str) -> None:
        self.blocks.append(("caveat", text))

    def ul(self, items: list[str]) -> None:
        self.blocks.append(("ul", items))

    def table(self, header: list[str], rows: list[list[Any]]) -> None:
        self.blocks.append(("table", (header, rows)))

    def img(self, path: Path, rel: str, caption: str) -> None:
        self.n_figures += 1
        self.blocks.append(("img", (path, rel, f"Figure {self.n_figures}. {caption}")))

    def details(self, summary: str, text: str, link: str) -> None:
        """Collapsed ``text`` in the HTML; in the Markdown a link to the file ``link`` instead."""
        self.blocks.append(("details", (summary, text, link)))


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1200px;
padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.2em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
td.num{text-align:right;font-variant-numeric:tabular-nums}
th{background:#f2f2f2} tr:nth-child(even) td{background:#fafafa}
pre{background:#f6f8fa;padding:0.8em;overflow-x:auto;font-size:0.85em}
img{max-width:100%;border:1px solid #ddd;margin:0.3em 0 0.2em 0}
figure{margin:0 0 1.4em 0} figcaption{color:#444;font-size:0.9em}
h2{border-bottom:1px solid #ddd;padding-bottom:0.2em;margin-top:1.6em}
.caveat{background:#fff4e5;border-left:4px solid #f0a020;padding:0.5em 0.8em}
.muted{color:#666}
"""


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return stats.format_number(v)
    return str(v)


def _is_number(text: str) -> bool:
    return text.replace(",", "").replace(".", "").replace("-", "").replace(" %", "").isdigit()


def _render_html(doc: Document, title: str) -> str:
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>",
           f"<h1>{html.escape(title)}</h1>"]
    for kind, val in doc.blocks:
        if kind == "h":
            level, text = val
            out.append(f"<h{level}>{html.escape(text)}</h{level}>")
        elif kind == "p":
            out.append(f"<p>{html.escape(val)}</p>")
        elif kind == "caveat":
            out.append(f'<p class="caveat">{html.escape(val)}</p>')
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{html.escape(i)}</li>" for i in val) + "</ul>")
        elif kind == "table":
            header, rows = val
            out.append("<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header)
                       + "</tr></thead><tbody>")
            for r in rows:
                cells = [_cell(c) for c in r]
                out.append("<tr>" + "".join(f'<td class="num">{html.escape(c)}</td>' if _is_number(c)
                                            else f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
            out.append("</tbody></table>")
        elif kind == "img":
            path, rel, caption = val
            data = base64.b64encode(path.read_bytes()).decode("ascii")
            out.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
                       f'<figcaption>{html.escape(caption)} <span class="muted">({html.escape(rel)})</span>'
                       "</figcaption></figure>")
        elif kind == "details":
            summary, text, _ = val
            out.append(f"<details><summary>{html.escape(summary)}</summary><pre>{html.escape(text)}</pre></details>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _md_escape(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def _render_md(doc: Document, title: str) -> str:
    out = [f"# {title}", ""]
    for kind, val in doc.blocks:
        if kind == "h":
            level, text = val
            out += ["#" * level + " " + text, ""]
        elif kind == "p":
            out += [val, ""]
        elif kind == "caveat":
            out += [f"> {val}", ""]
        elif kind == "ul":
            out += [f"- {i}" for i in val] + [""]
        elif kind == "table":
            header, rows = val
            out.append("| " + " | ".join(_md_escape(h) for h in header) + " |")
            out.append("|" + "---|" * len(header))
            out += ["| " + " | ".join(_md_escape(_cell(c)) for c in r) + " |" for r in rows]
            out.append("")
        elif kind == "img":
            _, rel, caption = val
            out += [f"![{_md_escape(caption)}]({rel})", "", f"*{caption}*", ""]
        elif kind == "details":
            summary, _, link = val
            out += [f"{summary}: [{link}]({link})", ""]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------------------------
# sections of one condition
# ----------------------------------------------------------------------------------------------

def _comparison(doc: Document, rows: list[dict[str, str]]) -> None:
    doc.table(["section", "quantity", "ours", "paper"], [[r["section"], r["quantity"], r["ours"], r["paper"]]
                                                        for r in rows])


def _which_to_read(doc: Document, summary: dict[str, Any]) -> None:
    verdicts = summary.get("verdict", {})
    if not verdicts:
        return
    doc.h(3, "Which statistics to read")
    for err in stats.ERROR_COLUMNS:
        v = verdicts.get(err)
        if v is None:
            continue
        text = f"{stats.error_label(err)}: {v['message']}"
        if v.get("disagreements"):
            text += " Where they disagree: " + "; ".join(v["disagreements"]) + "."
        (doc.caveat if v["assumptions"] == "violated" else doc.p)(text)


def _success(doc: Document, summary: dict[str, Any]) -> None:
    doc.h(3, "Success rate")
    cis = summary.get("success_rate_ci", {})
    rows = []
    for m, per in summary.get("success_counts", {}).items():
        for s, c in per.items():
            ci = cis.get(m, {}).get(s)
            rows.append([stats.display_name(m), s, f"{c['success']} / {c['n']}",
                         stats.format_number(100 * c["success"] / c["n"], 1),
                         "-" if ci is None else f"{100 * ci['low']:.1f} - {100 * ci['high']:.1f}"])
    doc.table(["method", "scenario", "successes / trials", "success rate [%]", "Wilson 95 % CI [%]"], rows)


def _errors(doc: Document, summary: dict[str, Any]) -> None:
    doc.h(3, "Docking errors in the stop frame (all trials with a finite error, failures included)")
    for err, ent in summary.get("errors", {}).items():
        unit = stats.error_unit(err)
        rows = []
        for m, per in ent.get("by_method", {}).items():
            for s, d in per.items():
                if d.get("n", 0) == 0:
                    rows.append([stats.display_name(m), s, 0, "-", "-", "-", "-", "-"])
                    continue
                rows.append([stats.display_name(m), s, d["n"], stats.format_number(d["mean"]),
                             stats.format_number(d.get("sd")), stats.format_number(d["median"]),
                             f"{stats.format_number(d['q1'])} to {stats.format_number(d['q3'])}",
                             stats.format_number(d["max_abs"])])
        doc.p(stats.error_label(err))
        doc.table(["method", "scenario", "n", f"mean [{unit}]", f"sd [{unit}]", f"median [{unit}]",
                   f"IQR [{unit}]", f"max |e| [{unit}]"], rows)


def _reduction(doc: Document, summary: dict[str, Any]) -> None:
    red = summary.get("error_reduction", {})
    doc.h(3, "Error reduction")
    if red.get("reason"):
        doc.p(f"Not computed: {red['reason']}")
        return
    doc.p(f"{stats.display_name(red.get('method', ''))} vs {stats.display_name(red.get('baseline', ''))}: "
          f"{red.get('definition', '')}")
    scen: list[str] = []
    for err in stats.ERROR_COLUMNS:
        for s in red.get(err, {}).get("per_scenario", {}):
            if s not in scen:
                scen.append(s)

    def pct(v: float | None) -> str:
        return stats.format_number(None if v is None else 100 * v, 1)

    rows = []
    for err in stats.ERROR_COLUMNS:
        e = red.get(err, {})
        rows.append([stats.error_label(err)] + [pct(e.get("per_scenario", {}).get(s, {}).get("reduction"))
                                                for s in scen]
                    + [pct(e.get("mean_over_scenarios")), pct(e.get("pooled")),
                       pct(paper_reference.ERROR_REDUCTION[err])])
    ov = red.get("overall", {})
    rows.append(["overall"] + ["" for _ in scen] + [pct(ov.get("mean_over_scenarios")), pct(ov.get("pooled")),
                                                   pct(paper_reference.ERROR_REDUCTION["overall"])])
    doc.table(["error", *(f"{s} [%]" for s in scen), "mean over scenarios [%]", "pooled [%]", "paper [%]"], rows)


def _stat(res: dict[str, Any], key: str) -> str:
    return "-" if res.get(key) is None else stats.format_number(res[key], 3)


def _assumptions(doc: Document, summary: dict[str, Any]) -> None:
    doc.h(3, "Assumption checks of the ANOVA")
    rows = []
    for err, a in summary.get("assumptions", {}).items():
        lev, res = a.get("levene", {}), a.get("shapiro_residuals", {})
        cells = [c for per in a.get("shapiro_cells", {}).values() for c in per.values()]
        tested = [c for c in cells if c.get("p") is not None]
        low = sum(1 for c in tested if c["p"] <= stats.ALPHA)
        verdict = summary.get("verdict", {}).get(err, {}).get("assumptions", "-")
        rows.append([stats.error_label(err),
                     f"W = {_stat(lev, 'W')}, p = {stats.format_p(lev['p'])}" if lev.get("p") is not None
                     else f"- ({lev.get('reason', '')})",
                     f"W = {_stat(res, 'W')}, p = {stats.format_p(res['p'])}" if res.get("p") is not None
                     else f"- ({res.get('reason', '')})",
                     f"{low} of {len(tested)} tested cells with p <= {stats.ALPHA:g} "
                     f"({len(cells) - len(tested)} not testable)", verdict])
    doc.table(["error", f"Levene (center={stats.LEVENE_CENTER})", "Shapiro-Wilk on residuals",
               "Shapiro-Wilk per cell", "assumptions"], rows)
    cell_rows = []
    for err, a in summary.get("assumptions", {}).items():
        for m, per in a.get("shapiro_cells", {}).items():
            for s, c in per.items():
                cell_rows.append([stats.error_label(err), stats.display_name(m), s, c.get("n"), _stat(c, "W"),
                                  stats.format_p(c["p"]) if c.get("p") is not None else f"- ({c.get('reason', '')})"])
    doc.table(["error", "method", "scenario", "n", "W", "p"], cell_rows)


def _anova_table(doc: Document, table: list[dict[str, Any]], with_ss: bool) -> None:
    header = ["term", "df", *(["sum of squares", "mean square"] if with_ss else ["df residual"]), "F", "p"]
    rows = []
    for r in table:
        middle = ([stats.format_number(r["sum_sq"]), stats.format_number(r["mean_sq"])] if with_ss
                  else [stats.format_number(r.get("df_resid"), 0)])
        rows.append([r["term"], stats.format_number(r["df"], 0), *middle, stats.format_number(r.get("F")),
                     stats.format_p(r.get("p")) if r.get("p") is not None else f"- {r.get('reason', '')}".strip()])
    doc.table(header, rows)


def _anova(doc: Document, summary: dict[str, Any]) -> None:
    doc.h(3, f"ANOVA (type {stats.ANOVA_TYP}, method x scenario with interaction), as in the paper")
    for err, an in summary.get("anova", {}).items():
        v = summary.get("verdict", {}).get(err)
        doc.p(f"{stats.error_label(err)}: {an.get('design')} design, n = {an.get('n')}, "
              f"balanced = {an.get('balanced')}")
        if v is not None and v["assumptions"] == "violated":
            doc.caveat(f"Caveat: {stats.verdict_line(v)}.")
        if an.get("skipped"):
            doc.p(f"ANOVA skipped: {an.get('reason')}")
        else:
            _anova_table(doc, an.get("table", []), with_ss=True)
        if an.get("notes"):
            doc.ul(list(an["notes"]))


def _robust(doc: Document, summary: dict[str, Any]) -> None:
    robust = summary.get("robust", {})
    if not robust:
        return
    doc.h(3, "Robust tests: aligned rank transform ANOVA")
    doc.p("Each effect is tested on its own aligned ranks (Wobbrock et al. 2011): no normality assumption.")
    for err, r in robust.items():
        art = r.get("art_anova", {})
        doc.p(f"{stats.error_label(err)}: {art.get('design')} design, n = {art.get('n')}")
        if art.get("skipped"):
            doc.p(f"ART ANOVA skipped: {art.get('reason')}")
        else:
            _anova_table(doc, art.get("table", []), with_ss=False)
    doc.h(3, "Robust tests per scenario and per method")
    doc.p("Welch's test drops the equal-variance assumption, the rank tests (Mann-Whitney U for two groups, "
          "Kruskal-Wallis H for more) the normality assumption; unadjusted, one test per row.")
    rows = []
    for err, r in robust.items():
        for fam, label in (("method_within_scenario", "method within"), ("scenario_within_method", "scenario within")):
            for lev, e in r.get(fam, {}).items():
                where = lev if fam == "method_within_scenario" else stats.display_name(lev)
                rows.append([stats.error_label(err), f"{label} {where}", e["welch"]["test"],
                             stats.format_test(e["welch"]), e["rank"]["test"], stats.format_test(e["rank"])])
    doc.table(["error", "effect", "Welch test", "result", "rank test", "result"], rows)


def _simple(doc: Document, summary: dict[str, Any]) -> None:
    doc.h(3, "Simple main effects (pooled MSE of the full model)")
    rows = []
    for err, se in summary.get("simple_effects", {}).items():
        for fam, label in (("method_within_scenario", "method within"), ("scenario_within_method", "scenario within")):
            for lev, e in se.get(fam, {}).items():
                where = lev if fam == "method_within_scenario" else stats.display_name(lev)
                if e.get("F") is None:
                    rows.append([stats.error_label(err), f"{label} {where}", "-", "-", f"- ({e.get('reason', '')})"])
                else:
                    rows.append([stats.error_label(err), f"{label} {where}", f"{e['df_num']:.0f}, {e['df_den']:.0f}",
                                 stats.format_number(e["F"]), stats.format_p(e["p"])])
    doc.table(["error", "effect", "df", "F", "p"], rows)
    doc.h(3, "Pairwise comparisons (pooled MSE t tests, Holm-adjusted per family; the paper used Shaffer)")
    prow = []
    for err, se in summary.get("simple_effects", {}).items():
        unit = stats.error_unit(err)
        for r in stats.pairwise_table(se):
            where = r.get("scenario") or stats.display_name(r.get("method", ""))
            fam = "methods within " if r["family"] == "method_within_scenario" else "scenarios within "
            pair = (f"{stats.display_name(r['a'])} - {stats.display_name(r['b'])}"
                    if r["family"] == "method_within_scenario" else f"{r['a']} - {r['b']}")
            prow.append([stats.error_label(err), fam + str(where), pair,
                         f"{stats.format_number(r.get('diff'))} {unit}", stats.format_number(r.get("t")),
                         stats.format_p(r.get("p_raw")), stats.format_p(r.get("p_adj"))])
    doc.table(["error", "family", "pair", "mean difference", "t", "p raw", "p Holm"], prow)


def condition_figures(doc: Document, figure_dir: Path, summary: dict[str, Any], label: str,
                      captions: dict[str, str] | None = None) -> None:
    """Every figure in ``figure_dir``, captioned from :data:`FIGURE_CAPTIONS` and a study's own
    ``captions``, in their order; the folder then counts as shown."""
    doc.figure_dirs.add(figure_dir)
    captions = {**FIGURE_CAPTIONS, **(captions or {})}
    order = list(captions)
    figs = sorted(figure_dir.glob("*.png") if figure_dir.is_dir() else [],
                  key=lambda f: (order.index(f.name) if f.name in order else len(order), f.name))
    if not figs:
        doc.p(f"No figures in {figure_dir.name}/.")
        return
    red = summary.get("error_reduction", {})
    names = {"method": stats.display_name(red.get("method", "gr")),
             "baseline": stats.display_name(red.get("baseline", "cl"))}
    for f in figs:
        caption = captions[f.name].format(**names) if f.name in captions else figure_caption(f.name, **names)
        doc.img(f, f"{figure_dir.name}/{f.name}", f"{caption[:-1]} ({label})." if label else caption)


def figure_caption(file_name: str, method: str = "GR", baseline: str = "CL") -> str:
    """The one-sentence caption of a figure file (:data:`FIGURE_CAPTIONS`), or a plain one for unknown files."""
    template = FIGURE_CAPTIONS.get(file_name)
    if template is None:
        return f"{Path(file_name).stem.replace('_', ' ').capitalize()} (no caption recorded for this file)."
    return template.format(method=method, baseline=baseline)


def _condition(doc: Document, results: Path, cond: str, summary: dict[str, Any], figures: bool = True) -> Path:
    """The section of one condition, with its figures unless ``figures`` is False (a study that draws
    its own, as cartdock realism); returns its figure folder."""
    doc.h(2, f"Results: condition {cond}" if cond else "Results")
    doc.p(f"{summary.get('n_trials')} trials; methods: "
          f"{', '.join(stats.display_name(m) for m in summary.get('methods', []))}; "
          f"scenarios: {', '.join(summary.get('scenarios', []))}")
    rows = stats.comparison_rows(summary)
    headline = [r for r in rows if r["section"].startswith(HEADLINE_SECTIONS)]
    doc.h(3, "Ours beside the paper")
    _comparison(doc, headline)
    _which_to_read(doc, summary)
    figure_dir = results / ("figures" if cond in ("", "paper") else f"figures_{cond}")
    if figures:
        doc.h(3, "Figures")
        condition_figures(doc, figure_dir, summary, f"condition {cond}" if cond not in ("", "paper") else "")
    _success(doc, summary)
    _errors(doc, summary)
    _reduction(doc, summary)
    if summary.get("pooled_tests_skipped"):
        doc.p(f"Tests skipped: {summary['pooled_tests_skipped']}.")
    else:
        _assumptions(doc, summary)
        _anova(doc, summary)
        _robust(doc, summary)
        _simple(doc, summary)
    doc.h(3, "Tests per scenario and method, ours beside the paper")
    _comparison(doc, [r for r in rows if not r["section"].startswith(HEADLINE_SECTIONS)])
    choices = summary.get("choices", {})
    if choices:
        doc.h(3, "Definitions and choices")
        doc.ul([f"{k}: {v}" for k, v in choices.items()])
    return figure_dir


# ----------------------------------------------------------------------------------------------
# inputs, manifest, entry point
# ----------------------------------------------------------------------------------------------

def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from None


def _summaries(results: Path) -> list[tuple[str, dict[str, Any]]]:
    """(condition, summary) pairs: the study's own ``summary*.json`` files if any (they carry the
    method/baseline the study chose), else summaries recomputed from ``trials.csv`` per condition."""
    if not results.exists():
        raise FileNotFoundError(f"results directory {results} does not exist")
    if not results.is_dir():
        raise FileNotFoundError(f"{results} is not a directory: give the results directory of a study")
    files = sorted(results.glob("summary*.json"), key=lambda f: (f.name != "summary.json", f.name))
    if files:
        out = []
        for f in files:
            cond = f.stem[len("summary"):].lstrip("_")
            out.append(((cond or "paper") if len(files) > 1 else cond, _read_json(f)))
        return out
    trials_csv = results / "trials.csv"
    if trials_csv.exists():
        trials = pd.read_csv(trials_csv)
        return [(cond, stats.summarize(part)) for cond, part in stats.split_conditions(trials).items()]
    raise FileNotFoundError(f"{results} holds neither trials.csv nor summary*.json: not a results directory")


def manifest_summary(manifest: dict[str, Any]) -> list[str]:
    """The lines worth reading of a run manifest: study, commit, seed, trials, versions, machine."""
    config = manifest.get("config", {}) if isinstance(manifest.get("config"), dict) else {}
    seed = manifest.get("base_seed", config.get("base_seed"))
    versions = manifest.get("versions", {}) if isinstance(manifest.get("versions"), dict) else {}
    shown = [k for k in MANIFEST_VERSIONS if k in versions] + sorted(k for k in versions if k not in MANIFEST_VERSIONS)
    machine = manifest.get("machine", {}) if isinstance(manifest.get("machine"), dict) else {}
    lines = [f"study: {manifest.get('study', '-')}", f"git commit: {manifest.get('git_commit', '-')}",
             f"base seed: {'-' if seed is None else seed}",
             f"trials: {manifest.get('n_trials', '-')}, jobs: {manifest.get('jobs', '-')}"]
    if versions:
        lines.append("versions: " + ", ".join(f"{k} {versions[k]}" for k in shown))
    if machine:
        lines.append(f"machine: {machine.get('platform', '-')}, {machine.get('cpus', '-')} CPUs")
    return lines


def _manifest(doc: Document, results: Path) -> None:
    doc.h(2, "Run manifest")
    path = results / "manifest.json"
    if not path.exists():
        doc.p("No manifest.json in the results directory.")
        return
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        doc.p(f"manifest.json is not valid JSON: {exc}")
        return
    doc.ul(manifest_summary(manifest) if isinstance(manifest, dict) else [f"manifest: {manifest}"])
    text = json.dumps(manifest, indent=2, sort_keys=True)
    doc.details(f"Full manifest.json ({text.count(chr(10)) + 1} lines: configuration and every trial's seed)",
                text, "manifest.json")


def paper_protocol(trials: pd.DataFrame) -> pd.DataFrame:
    """The rows of ``trials`` run on the paper's protocol (:data:`PAPER_PROTOCOL`)."""
    keep = pd.Series(True, index=trials.index)
    for column, value in PAPER_PROTOCOL.items():
        if column in trials.columns:
            keep &= trials[column].astype("string").fillna("") == value
    return trials[keep]


def _claims_verdict(doc: Document, results: Path) -> None:
    """The paper's claims, one line each (`experiments.analysis.claims.verdicts`), on the GR/PID and
    CL/PID trials of its protocol in ``results/trials.csv``; nothing when there are none."""
    path = results / TRIALS_CSV
    if not path.exists():
        return
    lines = verdicts(paper_protocol(pd.read_csv(path)))
    if all(v.holds is None for v in lines):
        return
    doc.h(2, "Verdict: the paper's claims on our trials")
    doc.p("GR and CL with PID on the paper's protocol; rates with their Wilson 95 % intervals, errors as the "
          "largest |error| at the stop.")
    doc.ul([v.line() for v in lines])


def protocol_sections(doc: Document, results: Path, *, figures: bool = True) -> None:
    """The sections of a study on the paper's protocol: the verdict on the paper's claims, what it
    reproduces, then one section per condition (``summary*.json``, or summaries recomputed from
    ``trials.csv``), each with its figures unless ``figures`` is False (a study that draws its own)."""
    _claims_verdict(doc, results)
    doc.p("Reproduction of the docking study of Chinchilla et al. (RA-L 2025, sec. V): GR vs CL in the "
          "SC, SW, DC and TW scenarios. Errors are the robot's signed pose in the stop frame S when it stops.")
    for cond, summary in _summaries(results):
        _condition(doc, results, cond, summary, figures=figures)


def build_report(results_dir: str | os.PathLike[str], study: Any = None) -> tuple[str, str]:
    """The report of ``results_dir`` as (HTML text, Markdown text), without writing anything:
    ``study``'s sections (`experiments.studies.base.Study.report`; without one, those of a study on
    the paper's protocol), the figures no section showed, the paper's findings and the manifest.

    Raises FileNotFoundError (one line, naming the path) when ``results_dir`` is missing, not a
    directory or holds neither ``summary*.json`` nor ``trials.csv``; ValueError for a summary that is
    not valid JSON.
    """
    results = Path(results_dir)
    if not results.is_dir():
        raise FileNotFoundError(f"results directory {results} does not exist or is not a directory")
    title = f"CartDock results: {results.name or results.resolve().name}"
    doc = Document()
    if study is None:
        protocol_sections(doc, results)
    else:
        study.report(doc, results)
    others = [d for d in sorted(results.glob("figures*"), key=lambda d: (d.name != "figures", d.name))
              if d.is_dir() and d not in doc.figure_dirs]
    for d in others:
        doc.h(2, f"Other figures: {d.name}/")
        condition_figures(doc, d, {}, d.name)
    doc.h(2, "The paper's findings, as published (sec. V-B, VI)")
    doc.p("These are the paper's statements, not ours; ours are in the sections above.")
    doc.ul(list(paper_reference.FINDINGS))
    _manifest(doc, results)
    return _render_html(doc, title), _render_md(doc, title)


def write_report(results_dir: str | os.PathLike[str], study: Any = None, *, markdown: bool = True) -> Path:
    """Write ``DIR/report.html`` (self-contained, figures embedded) and, if ``markdown``,
    ``DIR/report.md``, both atomically; returns the HTML path. Errors as :func:`build_report`."""
    results = Path(results_dir)
    html_text, md_text = build_report(results, study)
    path = write_atomic(results / REPORT_HTML, html_text)
    if markdown:
        write_atomic(results / REPORT_MD, md_text)
    return path


__all__ = ["FIGURE_CAPTIONS", "PAPER_PROTOCOL", "REPORT_HTML", "REPORT_MD", "Document", "build_report",
           "condition_figures", "figure_caption", "manifest_summary", "paper_protocol", "protocol_sections",
           "write_report"]
