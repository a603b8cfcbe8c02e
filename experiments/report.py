"""One self-contained report of a results directory: ``DIR/report.html`` (and ``DIR/report.md``).

``write_report(DIR)`` reads

- ``DIR/summary.json`` and any ``DIR/summary_<condition>.json`` (written by the study, which chose
  the compared methods), or, if there is none, ``DIR/trials.csv``, from which the statistics are
  recomputed, one section per ``condition``;
- ``DIR/manifest.json`` if present (seeds, git commit, package versions);
- every ``DIR/figures/*.png`` (and ``DIR/figures_<condition>/*.png``), embedded in the HTML as
  base64 (the Markdown links to the files).

and writes the HTML (and the Markdown beside it) atomically. The tables put our results beside
the paper's (:func:`experiments.stats.comparison_rows`), then the success rates, error statistics,
assumption checks, ANOVA tables, simple main effects, Holm-adjusted pairwise comparisons and
error reductions, and the definitions used.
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

from experiments import paper_reference as paper
from experiments import stats
from experiments.io import write_atomic

REPORT_HTML = "report.html"
REPORT_MD = "report.md"


@dataclass
class _Doc:
    """A tiny document model rendered to both HTML and Markdown."""

    blocks: list[tuple[str, Any]] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", (level, text)))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: list[str]) -> None:
        self.blocks.append(("ul", items))

    def table(self, header: list[str], rows: list[list[Any]]) -> None:
        self.blocks.append(("table", (header, rows)))

    def pre(self, text: str) -> None:
        self.blocks.append(("pre", text))

    def img(self, path: Path, rel: str) -> None:
        self.blocks.append(("img", (path, rel)))


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1200px;
padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.2em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f2f2f2} tr:nth-child(even) td{background:#fafafa}
pre{background:#f6f8fa;padding:0.8em;overflow-x:auto;font-size:0.85em}
img{max-width:100%;border:1px solid #ddd;margin:0.3em 0 1.2em 0}
h2{border-bottom:1px solid #ddd;padding-bottom:0.2em;margin-top:1.6em}
.muted{color:#666}
"""


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _render_html(doc: _Doc, title: str) -> str:
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>"]
    for kind, val in doc.blocks:
        if kind == "h":
            level, text = val
            out.append(f"<h{level}>{html.escape(text)}</h{level}>")
        elif kind == "p":
            out.append(f"<p>{html.escape(val)}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{html.escape(i)}</li>" for i in val) + "</ul>")
        elif kind == "table":
            header, rows = val
            out.append("<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header)
                       + "</tr></thead><tbody>")
            for r in rows:
                out.append("<tr>" + "".join(f"<td>{html.escape(_cell(c))}</td>" for c in r) + "</tr>")
            out.append("</tbody></table>")
        elif kind == "pre":
            out.append(f"<pre>{html.escape(val)}</pre>")
        elif kind == "img":
            path, rel = val
            data = base64.b64encode(path.read_bytes()).decode("ascii")
            out.append(f'<figure><img alt="{html.escape(rel)}" src="data:image/png;base64,{data}">'
                       f'<figcaption class="muted">{html.escape(rel)}</figcaption></figure>')
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _md_escape(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def _render_md(doc: _Doc, title: str) -> str:
    out = [f"# {title}", ""]
    for kind, val in doc.blocks:
        if kind == "h":
            level, text = val
            out += ["#" * level + " " + text, ""]
        elif kind == "p":
            out += [val, ""]
        elif kind == "ul":
            out += [f"- {i}" for i in val] + [""]
        elif kind == "table":
            header, rows = val
            out.append("| " + " | ".join(_md_escape(h) for h in header) + " |")
            out.append("|" + "---|" * len(header))
            out += ["| " + " | ".join(_md_escape(_cell(c)) for c in r) + " |" for r in rows]
            out.append("")
        elif kind == "pre":
            out += ["```", val, "```", ""]
        elif kind == "img":
            _, rel = val
            out += [f"![{rel}]({rel})", ""]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------------------------
# sections
# ----------------------------------------------------------------------------------------------

def _fmt_p(p: float | None) -> str:
    if p is None:
        return "-"
    return (f"{p:.4f}" if p >= 1e-4 else f"{p:.2e}") + f" {stats.stars(p)}"


def _comparison(doc: _Doc, summary: dict[str, Any]) -> None:
    doc.h(3, "Ours beside the paper")
    doc.table(["section", "quantity", "ours", "paper"],
              [[r["section"], r["quantity"], r["ours"], r["paper"]] for r in stats.comparison_rows(summary)])


def _success(doc: _Doc, summary: dict[str, Any]) -> None:
    doc.h(3, "Success rate")
    scen = summary.get("scenarios", [])
    rows = []
    for m, per in summary.get("success_counts", {}).items():
        rows.append([m] + [f"{100 * c['success'] / c['n']:.0f} % ({c['success']}/{c['n']})" if (c := per.get(s))
                           else "-" for s in scen])
    doc.table(["method", *scen], rows)


def _errors(doc: _Doc, summary: dict[str, Any]) -> None:
    doc.h(3, "Docking errors in the stop frame (all trials with a finite error, failures included)")
    rows = []
    for err, ent in summary.get("errors", {}).items():
        for m, per in ent.get("by_method", {}).items():
            for s, d in per.items():
                if d.get("n", 0) == 0:
                    rows.append([err, m, s, 0, "-", "-", "-", "-", "-"])
                    continue
                sd = "-" if d.get("sd") is None else f"{d['sd']:.3g}"
                rows.append([err, m, s, d["n"], f"{d['mean']:.3g}", sd, f"{d['median']:.3g}",
                             f"[{d['q1']:.3g}, {d['q3']:.3g}]", f"{d['max_abs']:.3g}"])
    doc.table(["error", "method", "scenario", "n", "mean", "sd", "median", "IQR", "max |e|"], rows)


def _assumptions(doc: _Doc, summary: dict[str, Any]) -> None:
    doc.h(3, "Assumption checks")
    rows = []
    for err, a in summary.get("assumptions", {}).items():
        lev, res = a.get("levene", {}), a.get("shapiro_residuals", {})
        cells = [c for per in a.get("shapiro_cells", {}).values() for c in per.values()]
        tested = [c for c in cells if c.get("p") is not None]
        low = sum(1 for c in tested if c["p"] <= stats.ALPHA)
        rows.append([err,
                     f"W = {lev['W']:.3g}, p = {_fmt_p(lev['p'])}" if lev.get("p") is not None
                     else f"- ({lev.get('reason', '')})",
                     f"W = {res['W']:.3g}, p = {_fmt_p(res['p'])}" if res.get("p") is not None
                     else f"- ({res.get('reason', '')})",
                     f"{low} of {len(tested)} tested cells with p <= 0.05 ({len(cells) - len(tested)} not testable)"])
    doc.table(["error", f"Levene (center={stats.LEVENE_CENTER})", "Shapiro-Wilk on residuals",
               "Shapiro-Wilk per cell"], rows)
    cell_rows = []
    for err, a in summary.get("assumptions", {}).items():
        for m, per in a.get("shapiro_cells", {}).items():
            for s, c in per.items():
                cell_rows.append([err, m, s, c.get("n"), c.get("W"), _fmt_p(c.get("p")) if c.get("p") is not None
                                  else f"- ({c.get('reason', '')})"])
    doc.table(["error", "method", "scenario", "n", "W", "p"], cell_rows)


def _anova(doc: _Doc, summary: dict[str, Any]) -> None:
    doc.h(3, f"ANOVA (type {stats.ANOVA_TYP}, method x scenario with interaction)")
    for err, an in summary.get("anova", {}).items():
        notes = list(an.get("notes", []))
        head = f"{err}: {an.get('design')} design, n = {an.get('n')}, balanced = {an.get('balanced')}"
        doc.p(head)
        if an.get("skipped"):
            doc.p(f"ANOVA skipped: {an.get('reason')}")
        else:
            doc.table(["term", "df", "sum of squares", "mean square", "F", "p"],
                      [[r["term"], f"{r['df']:.0f}", r["sum_sq"], r["mean_sq"], r["F"], _fmt_p(r["p"])
                        if r["p"] is not None else "-"] for r in an.get("table", [])])
        if notes:
            doc.ul(notes)


def _simple(doc: _Doc, summary: dict[str, Any]) -> None:
    doc.h(3, "Simple main effects (pooled MSE of the full model)")
    rows = []
    for err, se in summary.get("simple_effects", {}).items():
        for fam, label in (("method_within_scenario", "method within"), ("scenario_within_method", "scenario within")):
            for lev, e in se.get(fam, {}).items():
                if e.get("F") is None:
                    rows.append([err, f"{label} {lev}", "-", "-", f"- ({e.get('reason', '')})"])
                else:
                    rows.append([err, f"{label} {lev}", f"{e['df_num']:.0f}, {e['df_den']:.0f}", e["F"],
                                 _fmt_p(e["p"])])
    doc.table(["error", "effect", "df", "F", "p"], rows)
    doc.h(3, "Pairwise comparisons (pooled MSE t tests, Holm-adjusted per family; the paper used Shaffer)")
    prow = []
    for err, se in summary.get("simple_effects", {}).items():
        for r in stats.pairwise_table(se):
            where = r.get("scenario") or r.get("method")
            fam = "methods within " if r["family"] == "method_within_scenario" else "scenarios within "
            prow.append([err, fam + str(where), f"{r['a']} - {r['b']}", r.get("diff"), r.get("t"),
                         _fmt_p(r.get("p_raw")), _fmt_p(r.get("p_adj"))])
    doc.table(["error", "family", "pair", "mean difference", "t", "p raw", "p Holm"], prow)


def _reduction(doc: _Doc, summary: dict[str, Any]) -> None:
    red = summary.get("error_reduction", {})
    doc.h(3, "Error reduction")
    if red.get("reason"):
        doc.p(f"Not computed: {red['reason']}")
        return
    doc.p(f"{red.get('method')} vs {red.get('baseline')}: {red.get('definition', '')}")
    scen: list[str] = []
    for err in stats.ERROR_COLUMNS:
        for s in red.get(err, {}).get("per_scenario", {}):
            if s not in scen:
                scen.append(s)

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f} %"

    rows = []
    for err in stats.ERROR_COLUMNS:
        e = red.get(err, {})
        rows.append([err] + [pct(e.get("per_scenario", {}).get(s, {}).get("reduction")) for s in scen]
                    + [pct(e.get("mean_over_scenarios")), pct(e.get("pooled")), pct(paper.ERROR_REDUCTION[err])])
    ov = red.get("overall", {})
    rows.append(["overall"] + ["" for _ in scen] + [pct(ov.get("mean_over_scenarios")), pct(ov.get("pooled")),
                                                   pct(paper.ERROR_REDUCTION["overall"])])
    doc.table(["error", *scen, "mean over scenarios", "pooled", "paper"], rows)


def _summary_sections(doc: _Doc, summary: dict[str, Any]) -> None:
    doc.p(f"{summary.get('n_trials')} trials; methods: {', '.join(summary.get('methods', []))}; "
          f"scenarios: {', '.join(summary.get('scenarios', []))}")
    _comparison(doc, summary)
    doc.h(3, "Ours beside the paper (plain text)")
    doc.pre(stats.format_comparison(summary))
    _success(doc, summary)
    _errors(doc, summary)
    _reduction(doc, summary)
    _assumptions(doc, summary)
    _anova(doc, summary)
    _simple(doc, summary)
    choices = summary.get("choices", {})
    if choices:
        doc.h(3, "Definitions and choices")
        doc.ul([f"{k}: {v}" for k, v in choices.items()])


# ----------------------------------------------------------------------------------------------
# entry point
# ----------------------------------------------------------------------------------------------

def _summaries(results: Path) -> list[tuple[str, dict[str, Any]]]:
    """(heading, summary) pairs: the study's own ``summary*.json`` files if any (they carry the
    method/baseline the study chose), else summaries recomputed from ``trials.csv`` per condition."""
    files = sorted(results.glob("summary*.json"), key=lambda f: (f.name != "summary.json", f.name))
    if files:
        out = []
        for f in files:
            cond = f.stem[len("summary"):].lstrip("_")
            out.append(((cond or "paper") if len(files) > 1 else cond, json.loads(f.read_text())))
        return out
    trials_csv = results / "trials.csv"
    if trials_csv.exists():
        trials = pd.read_csv(trials_csv)
        return [(cond, stats.summarize(part)) for cond, part in stats.split_conditions(trials).items()]
    raise FileNotFoundError(f"{results} holds neither trials.csv nor summary*.json")


def _figure_dirs(results: Path) -> list[Path]:
    """``DIR/figures`` first, then any ``DIR/figures_<condition>``."""
    dirs = [d for d in results.glob("figures*") if d.is_dir()]
    return sorted(dirs, key=lambda d: (d.name != "figures", d.name))


def build_report(results_dir: str | os.PathLike[str]) -> tuple[str, str]:
    """The report of ``results_dir`` as (HTML text, Markdown text), without writing anything."""
    results = Path(results_dir)
    title = f"CartDock results: {results.name or results.resolve().name}"
    doc = _Doc()
    doc.p("Reproduction of the docking study of Chinchilla et al. (RA-L 2025, sec. V): GR vs CL in the "
          "SC, SW, DC and TW scenarios. Errors are the robot's signed pose in the stop frame S when it stops.")
    for cond, summary in _summaries(results):
        doc.h(2, f"Results: condition {cond}" if cond else "Results")
        _summary_sections(doc, summary)
    doc.h(2, "The paper's findings (sec. V-B, VI)")
    doc.ul(list(paper.FINDINGS))
    manifest = results / "manifest.json"
    doc.h(2, "Manifest")
    if manifest.exists():
        try:
            text = json.dumps(json.loads(manifest.read_text()), indent=2, sort_keys=True)
        except json.JSONDecodeError as exc:
            text = f"manifest.json is not valid JSON: {exc}"
        doc.pre(text)
    else:
        doc.p("No manifest.json in the results directory.")
    doc.h(2, "Figures")
    n_figs = 0
    for d in _figure_dirs(results):
        figs = sorted(d.glob("*.png"))
        if figs and d.name != "figures":
            doc.h(3, d.name)
        for f in figs:
            doc.img(f, f"{d.name}/{f.name}")
            n_figs += 1
    if not n_figs:
        doc.p("No figures in DIR/figures.")
    return _render_html(doc, title), _render_md(doc, title)


def write_report(results_dir: str | os.PathLike[str], *, markdown: bool = True) -> Path:
    """Write ``DIR/report.html`` (self-contained, figures embedded) and, if ``markdown``,
    ``DIR/report.md``, both atomically; returns the HTML path."""
    results = Path(results_dir)
    html_text, md_text = build_report(results)
    path = write_atomic(results / REPORT_HTML, html_text)
    if markdown:
        write_atomic(results / REPORT_MD, md_text)
    return path


__all__ = ["REPORT_HTML", "REPORT_MD", "build_report", "write_report"]
