"""The measured tables of README.md and ``docs/``, written from results folders.

A table in a Markdown page sits between two markers::

    <!-- table:NAME -->
    ...
    <!-- /table:NAME -->

`update_docs` rewrites every such block whose results folder it is given: the block's first line
is a stamp naming the command and the git commit that made the folder (from its
``manifest.json``, or the ``git_commit`` of the file itself, as in ``bench.json``), then the
table. Blocks of studies not given are left as they are. ``NAME`` is a key of `TABLES`; its
results folder is ``blocks[NAME]`` if given (that block alone), else ``results[NAME]``, else
``results[STUDY]`` with ``STUDY`` the part of ``NAME`` before the first ``-`` (a study's folder
fills all its blocks: ``paper-scenarios`` reads the ``paper`` folder):

================== ======================= =====================================================
block              files read              table
================== ======================= =====================================================
paper              summary.json            GR and CL success per scenario, GR's largest stop
                                           errors and the error reduction, beside the paper's
paper-scenarios    summary.json            per scenario and method: docked, mean and max |x|,
                                           max |y|, |yaw|, localizer ms per scan
filters            filters.csv             per condition, localizer and belief: docked, mean
                                           |x|, sd of y and yaw at the stop, estimate jitter
realism            realism.csv             docked per profile (rows) and localizer (columns),
                                           one count per belief
realism-estimators estimators.csv          per profile variant, prior arm and estimator: docked,
                                           median / max |x|, |y|, |yaw|, lost vs raw, NEES, NIS
realism-           consistency.csv         GR's mean NEES per profile variant, prior arm and
consistency                                evidence, against its 95 % band
sensitivity        sensitivity.csv         docked per setting and method, GR's max |x|
sweep              envelope.json           per method: success, cells >= 95 %, the docking
                                           region, success per start distance
robustness         robustness.json         success per family and method, pooled success with
                                           its Wilson interval, median / p95 |x|
learned,           learned.json            per set and controller: success with its Wilson
learned-scan,                              interval, spread, time to stop, collisions
learned-robustness,
learned-imitation
docking            docking.json            per set, method and retry setting: success with its
                                           Wilson interval, attempts, retry cost, failures
bench              bench.json              env steps/s and localizer ms per scan beside the
                                           references of the same run
================== ======================= =====================================================

``cartdock docs --results DIR...`` calls `update_docs` with the folders it is given.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from pathlib import Path

import pandas as pd

MARKER = re.compile(r"(?P<open><!-- table:(?P<name>[A-Za-z0-9_-]+) -->)\n(?P<body>.*?)"
                    r"(?P<close><!-- /table:(?P=name) -->)", re.S)
SCENARIOS = ("SC", "SW", "DC", "TW")
ERRORS = (("y_err_mm", "y"), ("x_err_mm", "x"), ("yaw_err_deg", "yaw"))
REPS_STUDIES = ("paper", "filters", "realism", "sensitivity", "learned")  # the studies with --reps
# the options a study's stamp names from its manifest's config: (config key, option); lists joined by ','
CONFIG_FLAGS = {"docking": (("sets", "--sets"), ("methods", "--methods"), ("retries", "--retries"), ("n", "--n")),
                "learned": (("localizers", "--localizer"), ("sets", "--set")),
                "realism": (("profiles", "--profiles"), ("localizers", "--localizers"),
                            ("controllers", "--controllers"))}


# -- helpers ---------------------------------------------------------------------------------------

def _json(folder: Path, name: str) -> dict:
    path = Path(folder) / name
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: is {folder} a results folder of the right study?")
    return json.loads(path.read_text(encoding="utf-8"))


def _csv(folder: Path, name: str) -> pd.DataFrame:
    path = Path(folder) / name
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: is {folder} a results folder of the right study?")
    return pd.read_csv(path)


def _num(value, digits: int = 1, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:,.{digits}f}{unit}"


def _pct(rate) -> str:
    return _num(None if rate is None else 100 * rate, 0)


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(head: list[str], rows: list[list]) -> list[str]:
    return [_row(head), "|" + "---|" * len(head), *(_row(r) for r in rows)]


# -- renderers: results folder -> Markdown lines ---------------------------------------------------

def paper_table(folder: Path) -> list[str]:
    s = _json(folder, "summary.json")
    paper = s.get("paper", {})
    scenarios = [sc for sc in SCENARIOS if sc in s["scenarios"]] + [sc for sc in s["scenarios"] if sc not in SCENARIOS]
    rows = []
    for method in s["methods"]:
        ours = " / ".join(_pct(s["success_rate"][method].get(sc)) for sc in scenarios) + " %"
        theirs = paper.get("success_rate", {}).get(method.upper())
        ref = " / ".join(_pct(theirs.get(sc)) for sc in scenarios) + " %" if theirs else "-"
        rows.append([f"{method.upper()} success, {' / '.join(scenarios)}", ours, ref])
    method = s["error_reduction"]["method"]
    baseline = s["error_reduction"]["baseline"]
    acc = s["accuracy"][method]["all"]
    bound = paper.get("accuracy_gr", {})
    rows.append([f"{method.upper()} max \\|x\\| / \\|y\\| / \\|yaw\\|",
                 f"{acc['max_abs_x_err_mm']:.1f} mm / {acc['max_abs_y_err_mm']:.2f} mm / "
                 f"{acc['max_abs_yaw_err_deg']:.2f}°",
                 f"±{bound['position_mm']:.2f} mm (x or y) / ±{bound['yaw_deg']:.2f}°" if bound else "-"])
    kinds = ("y_err_mm", "x_err_mm", "yaw_err_deg", "overall")
    red = s["error_reduction"]
    ref_red = paper.get("error_reduction", {})
    rows.append([f"{method.upper()} error reduction vs {baseline.upper()}, y / x / yaw / overall",
                 " / ".join(_num(100 * red[k]["mean_over_scenarios"], 1) for k in kinds) + " %",
                 " / ".join(_num(100 * ref_red[k], 1) for k in kinds) + " %" if ref_red else "-"])
    timing = s.get("timing", {})
    if timing:
        ref_ms = paper.get("timing_ms", {})
        rows.append(["localizer ms per scan (median over trials)",
                     ", ".join(f"{m.upper()} {_num(timing[m]['median_ms'], 2)}" for m in s["methods"] if m in timing),
                     ", ".join(f"{k} {v:.0f}" for k, v in ref_ms.items()) + " (robot computer, with the controller)"
                     if ref_ms else "-"])
    return _table(["", "ours", "paper"], rows)


def paper_scenarios_table(folder: Path) -> list[str]:
    s = _json(folder, "summary.json")
    rows = []
    for method in s["methods"]:
        for sc in [sc for sc in SCENARIOS if sc in s["scenarios"]]:
            counts = s["success_counts"][method][sc]
            err = {e: s["errors"][e]["by_method"][method][sc] for e, _ in ERRORS}
            rows.append([method, sc, f"{counts['success']}/{counts['n']}",
                         f"{_num(err['x_err_mm']['mean_abs'])} / {_num(err['x_err_mm']['max_abs'])}",
                         _num(err["y_err_mm"]["max_abs"], 2), _num(err["yaw_err_deg"]["max_abs"], 2)])
    return _table(["method", "scenario", "docked", "\\|x\\| mean / max mm", "max \\|y\\| mm", "max \\|yaw\\| deg"],
                  rows) + ["", "Stop errors over all trials of the cell, docked or not (a failed trial's "
                           "error is where it stopped)."]


def filters_table(folder: Path) -> list[str]:
    t = _csv(folder, "filters.csv")
    rows = [[r.condition, r.localizer, r.controller, f"{round(r.success_pct * r.n / 100)}/{r.n}",
             _num(r.x_err_abs_mean_mm), _num(r.y_err_std_mm, 2), _num(r.yaw_err_std_deg, 2),
             _num(r.est_y_jitter_mm, 2)] for r in t.itertuples()]
    return _table(["condition", "localizer", "controller", "docked", "mean \\|x\\| mm", "sd y mm", "sd yaw deg",
                   "estimate y jitter mm"], rows)


def realism_table(folder: Path) -> list[str]:
    t = _csv(folder, "realism.csv")
    deskewed = [str(d).lower() in ("true", "1") for d in t["deskew"]]
    t["row"] = [p + (", de-skewed" if d else "") for p, d in zip(t["profile"], deskewed, strict=True)]
    localizers = list(dict.fromkeys(t["localizer"]))
    controllers = list(dict.fromkeys(t["controller"]))
    rows = []
    for row in dict.fromkeys(t["row"]):
        part = t[t["row"] == row]
        cells = []
        for loc in localizers:
            counts = [part[(part["localizer"] == loc) & (part["controller"] == c)]["docked"] for c in controllers]
            cells.append(" / ".join(str(int(c.iloc[0])) if len(c) else "-" for c in counts))
        rows.append([row, *cells])
    n = int(t["n"].max())
    return _table(["profile", *localizers], rows) + ["", f"Docked of {n} per cell, one count per controller: "
                                                     f"{' / '.join(controllers)}."]


def realism_estimators_table(folder: Path) -> list[str]:
    """The realism study's estimator comparison (``estimators.csv``): GR's trials per profile variant and
    prior arm, each estimator beside raw GR on the same seeds."""
    t = _csv(folder, "estimators.csv")

    def pair(r, name: str, digits: int) -> str:
        return f"{_num(getattr(r, f'median_abs_{name}'), digits)} / {_num(getattr(r, f'max_abs_{name}'), digits)}"

    rows = [[r.variant, "yes" if str(r.prior).lower() in ("true", "1") else "no", r.controller,
             f"{r.docked}/{r.n}", pair(r, "x_mm", 1), pair(r, "y_mm", 1), pair(r, "yaw_deg", 2), r.lost_vs_raw,
             _num(r.nees_mean, 1), _num(r.nees_within_95, 2), _num(getattr(r, "nis_mean", float("nan")), 1)]
            for r in t.itertuples()]
    return _table(["profile", "prior", "controller", "docked", "\\|x\\| mm median / max", "\\|y\\| mm median / max",
                   "\\|yaw\\| deg median / max", "lost vs raw", "NEES (3)", "NEES within 95 % (0.95)", "NIS (3)"],
                  rows)


def realism_consistency_table(folder: Path) -> list[str]:
    """GR's per-scan NEES per profile variant, prior arm and evidence (``consistency.csv``)."""
    t = _csv(folder, "consistency.csv")
    rows = [[r.variant, "yes" if str(r.prior).lower() in ("true", "1") else "no", r.evidence.replace("_", " "),
             r.scans, _num(r.nees_mean, 2), _num(r.r1, 2), f"{_num(r.band_low, 2)}-{_num(r.band_high, 2)}", r.verdict]
            for r in t.itertuples()]
    return _table(["profile", "prior", "evidence", "estimates", "mean NEES (3)", "lag-1 r", "95 % band", "verdict"],
                  rows)


def sensitivity_table(folder: Path) -> list[str]:
    t = _csv(folder, "sensitivity.csv")
    methods = list(dict.fromkeys(t["method"]))
    gr = [m for m in methods if m.startswith("gr/")]
    rows = []
    for setting in dict.fromkeys(t["setting"]):
        part = t[t["setting"] == setting].set_index("method")
        cells = [f"{int(part.loc[m, 'docked'])}/{int(part.loc[m, 'n'])}" if m in part.index else "-" for m in methods]
        worst = " / ".join(_num(part.loc[m, "max_abs_x_mm"]) if m in part.index else "-" for m in gr)
        rows.append([setting, *cells, worst])
    return _table(["setting", *methods, f"max \\|x\\| mm ({' / '.join(gr)})"], rows)


def sweep_table(folder: Path) -> list[str]:
    s = _json(folder, "envelope.json")
    distances = [f"{d:g}" for d in s["distances_m"]]

    def rate(r: dict) -> str:
        if not r["n"]:
            return "-"
        return f"{100 * r['rate']:.0f} % ({100 * r['wilson_low']:.0f}–{100 * r['wilson_high']:.0f})"

    rows = []
    for method, m in s["methods"].items():
        reg = m["region"]
        region = (f"{reg['y_mm'][0]:+g}…{reg['y_mm'][1]:+g} x {reg['yaw_deg'][0]:+g}…{reg['yaw_deg'][1]:+g}"
                  if reg else "none")
        inside = f"{reg['successes']}/{reg['n']}" if reg else "–"
        by_distance = " / ".join(_pct(m["by_distance_m"][d]["rate"]) if d in m["by_distance_m"] else "-"
                                 for d in distances) + " %"
        rows.append([method, rate(m), f"{m['cells_at_threshold']} of {m['cells']}", region, inside, by_distance])
    return _table(["method", "success (Wilson 95 %)", f"cells ≥ {100 * s['threshold']:.0f} %",
                   "docking region: y [mm] x yaw [°]", "docked in the region",
                   f"at {' / '.join(distances)} m"], rows)


def robustness_table(folder: Path) -> list[str]:
    s = _json(folder, "robustness.json")
    s = s.get("summary", s)
    methods = s["methods"]
    rows = []
    for family in s["families"]:
        rows.append([family, *(f"{c['successes']}/{c['n']}" if (c := s["cells"][m].get(family)) else "-"
                               for m in methods)])
    pooled = [s["cells"][m]["all"] for m in methods]
    rows.append(["**all** (Wilson 95 %)",
                 *(f"{100 * c['rate']:.1f} % ({c['successes']}/{c['n']}; {100 * c['wilson_low']:.0f}–"
                   f"{100 * c['wilson_high']:.0f})" for c in pooled)])
    rows.append(["collisions / wrong-target stops, all", *(f"{c['collision']} / {c['wrong_target']}" for c in pooled)])
    rows.append(["median / p95 \\|x\\| at the stop, all",
                 *(f"{_num(c['x_err_mm_median'])} / {_num(c['x_err_mm_p95'])} mm" for c in pooled)])
    return _table(["family", *methods], rows)


def learned_table(folder: Path) -> list[str]:
    s = _json(folder, "learned.json")
    rows = []
    for set_name, by_localizer in s["table"].items():
        for localizer, by_controller in by_localizer.items():
            for controller, c in by_controller.items():
                rows.append([set_name, f"{localizer} + {controller}",
                             f"{c['successes']}/{c['n']} ({100 * c['ci_low']:.1f}-{100 * c['ci_high']:.1f} %)",
                             f"{_num(c.get('sd_x_err_mm'), 2)} / {_num(c.get('sd_y_err_mm'), 2)}",
                             _num(c.get("sd_yaw_err_deg"), 3), _num(c.get("median_time_to_stop_s")),
                             f"{100 * c['collision_rate']:.0f} %"])
    return _table(["set", "method", "success (Wilson 95 %)", "sd x / y mm", "sd yaw deg", "median time to stop s",
                   "collisions"], rows) + ["", "Spread: sample sd of the stop errors over the successful trials."]


def docking_table(folder: Path) -> list[str]:
    from experiments.studies.docking import table, targets_text

    s = _json(folder, "docking.json")
    return [*(f"- {line}" for line in targets_text(s)), "", *_table(*table(s))]


def bench_table(folder: Path) -> list[str]:
    s = _json(folder, "bench.json")
    envs = s["env_steps_per_s"]
    refs = {k: v for k, v in envs.get("reference", {}).items() if isinstance(v, dict)}
    ref_text = ", ".join(f"{k} {v['median']:,.0f}" for k, v in refs.items())
    rows = [[f"env steps/s, {name}", f"{v['median']:,.0f}", ref_text if i == 0 else ""]
            for i, (name, v) in enumerate((k, v) for k, v in envs.items() if k != "reference")]
    loc = s.get("localizer_ms_per_scan")
    if loc:
        sizes = [str(n) for n in loc["sizes"]]
        beside = {"gr": "cv2.HoughLinesP", "cl": "sklearn.DBSCAN"}  # each reference beside what it is a step of
        for name, per_size in loc["localizers"].items():
            ref = loc["reference"].get(beside.get(name, ""))
            ref_text = f"{beside[name]} " + " / ".join(_num(ref[n]["median_ms"], 2) for n in sizes) if ref else ""
            rows.append([f"{name} ms per scan at {' / '.join(sizes)} points",
                         " / ".join(_num(per_size[n]["median_ms"], 2) for n in sizes), ref_text])
    policies = dict(s.get("policy_predict_ms", {}))
    reference_name = next((name for name in policies if name.endswith(" (reference)")), None)
    if reference_name is not None:
        ref_text = f"{reference_name.removesuffix(' (reference)')} {_num(policies.pop(reference_name)['median_ms'], 2)}"
        rows += [[f"{name} predict ms (one torch thread)", _num(v["median_ms"], 2), ref_text]
                 for name, v in policies.items()]
    startup = s.get("cli_startup", {})
    reference = startup.get("python -c pass (reference)")
    for name, v in startup.items():
        if v is not reference:
            rows.append([f"{name}, s", _num(v["median_s"], 3), f"python -c pass {_num(reference['median_s'], 3)}"])
    return _table(["", "ours (median)", "reference, same run"], rows)


#: Block name -> renderer (results folder -> Markdown lines).
TABLES: dict[str, Callable[[Path], list[str]]] = {
    "paper": paper_table, "paper-scenarios": paper_scenarios_table, "filters": filters_table,
    "realism": realism_table, "realism-estimators": realism_estimators_table,
    "realism-consistency": realism_consistency_table, "sensitivity": sensitivity_table,
    "sweep": sweep_table,
    "robustness": robustness_table, "learned": learned_table, "learned-scan": learned_table,
    "learned-robustness": learned_table, "learned-imitation": learned_table, "bench": bench_table,
    "docking": docking_table,
}


# -- stamps and the rewrite ------------------------------------------------------------------------

def provenance(folder: Path, study: str) -> dict:
    """``{"command", "commit", "date"}`` of a results folder, from its manifest (or its bench.json)."""
    folder = Path(folder)
    record: dict = {}
    for name in ("manifest.json", "bench.json"):
        if (folder / name).is_file():
            record = json.loads((folder / name).read_text(encoding="utf-8"))
            break
    runs = record.get("runs") or []
    commits = list(dict.fromkeys([r.get("git_commit") for r in runs if r.get("git_commit")]
                                 or [record.get("git_commit") or "unknown"]))
    config = record.get("config") or {}
    flags = []
    if config.get("quick") or record.get("quick"):
        flags.append("--quick")
    if study in REPS_STUDIES and config.get("reps") not in (None, 3):
        flags.append(f"--reps {config['reps']}")
    for key, option in CONFIG_FLAGS.get(study, ()):
        if key in config:
            value = config[key]
            flags.append(f"{option} {','.join(map(str, value)) if isinstance(value, list) else value}")
    date = (runs[-1].get("started", "") if runs else "")[:10]
    return {"command": " ".join([f"cartdock {study}", *flags, "--out", _shown(folder)]),
            "commits": [c[:7] for c in commits], "date": date}


def _shown(folder: Path) -> str:
    """The folder as a reader would type it: relative to the working directory when inside it."""
    try:
        return str(Path(folder).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return "DIR"


def stamp(folder: Path, study: str) -> str:
    p = provenance(folder, study)
    commits = ", ".join(f"`{c}`" for c in p["commits"])
    when = f", {p['date']}" if p["date"] else ""
    return f"_Generated by `cartdock docs` from `{p['command']}` (commit {commits}{when}); do not edit by hand._"


def render(name: str, folder: Path) -> str:
    """The body of block ``name`` from ``folder``: its stamp, a blank line, the table."""
    study = name.split("-")[0]
    return "\n".join([stamp(folder, study), "", *TABLES[name](Path(folder))]) + "\n"


def update_text(text: str, results: dict[str, Path], blocks: dict[str, Path] | None = None) -> str:
    """``text`` with every block whose folder is in ``blocks`` (by its name) or ``results`` (by its name
    or its study's) rewritten."""
    blocks = blocks or {}

    def replace(match: re.Match) -> str:
        name = match["name"]
        folder = blocks.get(name, results.get(name, results.get(name.split("-")[0])))
        if folder is None or name not in TABLES:
            return match[0]
        return f"{match['open']}\n{render(name, Path(folder))}{match['close']}"

    return MARKER.sub(replace, text)


def update_docs(results: dict[str, Path], docs_dir: Path, blocks: dict[str, Path] | None = None) -> list[Path]:
    """Rewrite the table blocks of every ``*.md`` under ``docs_dir`` and of the README.md beside it
    from ``results`` (study or block name -> results folder: a study's folder fills all its blocks)
    and ``blocks`` (block name -> results folder: that block alone); returns the files that changed."""
    docs_dir = Path(docs_dir)
    blocks = blocks or {}
    unknown = sorted((set(results) - set(TABLES) - {n.split("-")[0] for n in TABLES}) | (set(blocks) - set(TABLES)))
    if unknown:
        raise ValueError(f"no docs table for {', '.join(unknown)}; valid: {', '.join(TABLES)}")
    pages = sorted(docs_dir.rglob("*.md"))
    readme = Path(os.path.normpath(docs_dir / ".." / "README.md"))
    if readme.is_file():
        pages.append(readme)
    changed = []
    for page in pages:
        text = page.read_text(encoding="utf-8")
        new = update_text(text, results, blocks)
        if new != text:
            tmp = page.with_name(f".{page.name}.tmp")
            tmp.write_text(new, encoding="utf-8")
            os.replace(tmp, page)
            changed.append(page)
    return changed


__all__ = ["TABLES", "provenance", "render", "stamp", "update_docs", "update_text"]
