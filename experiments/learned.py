"""The learned policy against PID, raw and EKF-filtered (``cartdock learned``).

A thin layer over the shared study runner (`experiments.protocol`, `experiments.paper.run_study`):
every controller meets the very same trials (scenario, start offset, seed), so the comparison is
paired, and the results folder has the paper study's layout (``trials.csv``, ``trajectories.csv``,
``summary*.json`` with the statistics, ``figures*/``, ``report.html``).

Trial sets (``TRIAL_SETS``, each a function of the controllers, localizers, policy paths, reps,
seed and ``quick`` returning `protocol.TrialSpec` lists):

| set     | scenarios              | start offsets                                     | lidar        | drive          |
|---------|------------------------|---------------------------------------------------|--------------|----------------|
| `paper` | SC, SW, DC, TW         | the paper's (+50 mm, +10 deg), (-50, -10), (0, 0) | default      | default        |
| `hard`  | SC, SW, DC, TW, random | 3 drawn within +-100 mm, +-20 deg                 | `HARD_LIDAR` | default        |
| `worn`  | as `hard`, same seeds  | as `hard`                                         | `HARD_LIDAR` | `WORN_ROBOT`   |

times ``reps`` (3: 36 / 45 / 45 trials per localizer and controller). Another set (e.g. a
robustness suite's trial list) joins by one entry in ``TRIAL_SETS``; its trials are told apart by
trial id, not by their condition column.

On top of the shared summaries it writes, per set, localizer and controller:
``learned.json``, ``learned.md`` and ``learned.csv`` with the success rate and its Wilson 95 %
interval (`experiments.stats.wilson_interval`), the collision rate, the stop-error spread (sample
sd of x, y, yaw over the successful trials), the median time to stop and the median path length
(sum of the true positions' step lengths, successful trials), and ``figures_learned/learned.png``.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dock_env import PAPER_SCENARIOS
from experiments.io import TRAJECTORIES_CSV, manifest, write_atomic, write_json
from experiments.stats import wilson_interval

BASELINES = ("pid", "pid+ekf")
HARD_SCENARIOS = (*PAPER_SCENARIOS, "random")
TrialSet = Callable[..., list]


def _protocol_set(condition: str, scenarios: Sequence[str]) -> TrialSet:
    def build(controllers_: Sequence[str], localizers: Sequence[str], paths: dict, reps: int, base_seed: int,
              quick: bool) -> list:
        from experiments.protocol import build_trials

        paper = condition == "paper"
        return build_trials(localizers=localizers, controllers_=controllers_, scenarios=scenarios,
                            reps=(2 if paper else 1) if quick else reps, base_seed=base_seed, condition=condition,
                            starts=1 if quick else None if paper else 3, controller_paths=paths)

    build.__doc__ = f"the {condition!r} condition of experiments.protocol over {', '.join(scenarios)}"
    return build


TRIAL_SETS: dict[str, TrialSet] = {"paper": _protocol_set("paper", PAPER_SCENARIOS),
                                   "hard": _protocol_set("hard", HARD_SCENARIOS),
                                   "worn": _protocol_set("worn", HARD_SCENARIOS)}


def learned_trials(algo: str = "ppo", localizers: Sequence[str] = ("oracle", "gr"),
                   baselines: Sequence[str] = BASELINES, reps: int = 3, base_seed: int = 0,
                   quick: bool = False, sets: Sequence[str] = tuple(TRIAL_SETS), path=None) -> dict[str, list]:
    """``{set: trials}``: the learned policy (``path``: a saved one, default the shipped one) and the
    PID baselines on each trial set."""
    unknown = sorted(set(sets) - set(TRIAL_SETS))
    if unknown or not sets:
        raise ValueError(f"unknown trial set(s) {unknown or '(none given)'}; valid: {', '.join(TRIAL_SETS)}")
    ctrls = list(dict.fromkeys([*baselines, algo]))
    paths = {} if path is None else {algo: str(path)}
    return {name: TRIAL_SETS[name](ctrls, localizers, paths, reps, base_seed, quick) for name in sets}


def path_lengths(trajectories: pd.DataFrame) -> pd.Series:
    """Per trial id, the length (m) of the true path: sum over steps of |(dx, dy)|."""
    def length(g: pd.DataFrame) -> float:
        return float(np.hypot(np.diff(g["x_mm"].to_numpy(float)), np.diff(g["y_mm"].to_numpy(float))).sum() / 1000)

    return trajectories.sort_values(["trial_id", "t_s"]).groupby("trial_id")[["x_mm", "y_mm"]].apply(length)


def _flag(column: pd.Series) -> pd.Series:
    return column.astype(str).str.lower().isin(["true", "1", "1.0"])


def controller_stats(g: pd.DataFrame) -> dict[str, Any]:
    """Success (Wilson 95 %), collisions, stop-error mean and sd, median time to stop and path length
    of one group of trials (``success``/``collided`` as bools, errors over the successful trials)."""
    ok = g[g["success"]]
    n, k = int(len(g)), int(g["success"].sum())
    low, high = wilson_interval(k, n)
    stats: dict[str, Any] = {"n": n, "successes": k, "success_rate": k / n, "ci_low": low, "ci_high": high,
                             "collision_rate": float(g["collided"].mean())}
    for column in ("x_err_mm", "y_err_mm", "yaw_err_deg"):
        values = ok[column].astype(float).to_numpy()
        stats[f"mean_{column}"] = float(values.mean()) if values.size else None
        stats[f"sd_{column}"] = float(values.std(ddof=1)) if values.size > 1 else None
    for column, name in (("time_to_stop_s", "median_time_to_stop_s"), ("path_length_m", "median_path_length_m")):
        values = ok[column].astype(float).to_numpy()
        stats[name] = float(np.median(values)) if values.size else None
    return stats


def learned_table(trials: pd.DataFrame, set_of: dict[str, str]) -> dict:
    """{set: {localizer: {controller: stats, plus "by_scenario": {scenario: success rate}}}}; ``trials``
    needs a ``path_length_m`` column; ``set_of`` maps trial id -> set name."""
    df = trials[trials["trial_id"].isin(set_of)].copy()
    df["set"] = df["trial_id"].map(set_of)
    df["success"], df["collided"] = _flag(df["success"]), _flag(df["collided"])
    out: dict = {}
    for (name, localizer, controller), g in df.groupby(["set", "localizer", "controller"], sort=False):
        stats = controller_stats(g)
        stats["by_scenario"] = {str(s): float(c["success"].mean()) for s, c in g.groupby("scenario", sort=False)}
        out.setdefault(str(name), {}).setdefault(str(localizer), {})[str(controller)] = stats
    order = list(dict.fromkeys(set_of.values()))  # sets in the order given, controllers by name
    return {name: {loc: dict(sorted(by_ctrl.items())) for loc, by_ctrl in out[name].items()}
            for name in order if name in out}


def table_rows(table: dict) -> list[dict]:
    """One flat row per set, localizer and controller (the CSV)."""
    return [{"set": name, "localizer": loc, "controller": ctrl,
             **{k: v for k, v in stats.items() if k != "by_scenario"}}
            for name, by_loc in table.items() for loc, by_ctrl in by_loc.items() for ctrl, stats in by_ctrl.items()]


def _number(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def learned_markdown(table: dict) -> str:
    lines = []
    for name, by_loc in table.items():
        lines += [f"### set `{name}`", "",
                  "| localizer | controller | success (n) | 95 % CI | collisions | sd x mm | sd y mm | sd yaw deg "
                  "| median time to stop s | median path m | by scenario |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for localizer, by_ctrl in by_loc.items():
            for controller, s in by_ctrl.items():
                scenarios = " ".join(f"{sc} {100 * r:.0f}" for sc, r in s["by_scenario"].items())
                lines.append(
                    f"| {localizer} | {controller} | {100 * s['success_rate']:.1f} % ({s['successes']}/{s['n']}) "
                    f"| {100 * s['ci_low']:.1f}-{100 * s['ci_high']:.1f} % | {100 * s['collision_rate']:.0f} % "
                    f"| {_number(s['sd_x_err_mm'], '.2f')} | {_number(s['sd_y_err_mm'], '.2f')} "
                    f"| {_number(s['sd_yaw_err_deg'], '.3f')} | {_number(s['median_time_to_stop_s'], '.1f')} "
                    f"| {_number(s['median_path_length_m'], '.3f')} | {scenarios} |")
        lines.append("")
    lines.append("Success: Wilson 95 % interval. Spread (sample sd of the stop errors in S), time to stop and "
                 "path length (medians) over the successful trials; by scenario: success %.")
    return "\n".join(lines) + "\n"


def learned_figure(table: dict, path: Path) -> None:
    """Success with Wilson intervals, lateral spread and median time to stop, per set and method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = table_rows(table)
    sets = list(table)
    methods = list(dict.fromkeys(f"{r['localizer']}/{r['controller']}" for r in rows))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    width = 0.8 / max(1, len(methods))
    for k, method in enumerate(methods):
        picked = {r["set"]: r for r in rows if f"{r['localizer']}/{r['controller']}" == method}
        xs = np.array([i + (k - (len(methods) - 1) / 2) * width for i, s in enumerate(sets) if s in picked])
        got = [picked[s] for s in sets if s in picked]
        rate = np.array([100 * r["success_rate"] for r in got])
        err = np.array([[rate[i] - 100 * r["ci_low"], 100 * r["ci_high"] - rate[i]] for i, r in enumerate(got)]).T
        axes[0].bar(xs, rate, width, yerr=err, capsize=2, label=method)
        for ax, key in ((axes[1], "sd_y_err_mm"), (axes[2], "median_time_to_stop_s")):
            ax.bar(xs, [np.nan if r[key] is None else r[key] for r in got], width, label=method)
    titles = ("success % (Wilson 95 % interval)", "lateral spread at the stop: sd y (mm, log)",
              "median time to stop (s)")
    for ax, title in zip(axes, titles, strict=True):
        ax.set_xticks(range(len(sets)), sets)
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[1].set_yscale("log")
    axes[0].set_ylim(0, 105)
    axes[2].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, buffer.getvalue())


def run_learned(out: str | Path, algo: str = "ppo", path: str | None = None,
                localizers: Sequence[str] = ("oracle", "gr"), baselines: Sequence[str] = BASELINES,
                reps: int = 3, jobs: int = 1, base_seed: int = 0, quick: bool = False,
                sets: Sequence[str] = tuple(TRIAL_SETS), progress: bool = True) -> dict:
    """Run (or resume) the comparison into ``out``; returns the learned.json table.

    ``path``: a saved policy (default: the shipped one). Use a fresh ``out`` per policy: finished
    trials are recognised by their id, which names the algo, not the file.
    """
    import controllers
    from experiments.paper import run_study

    out = Path(out)
    policy = controllers.make(algo, path=path)  # fail now on an unknown algo or a missing file
    if policy.observation_mode == "scan":
        raise ValueError(f"{policy.path} is a scan-observation policy; the study envs give 'estimate' observations")
    unknown = sorted(set(baselines) - set(BASELINES) - {"pid+ukf"})
    if unknown:
        raise ValueError(f"unknown baseline(s) {unknown}; valid: pid, pid+ekf, pid+ukf")
    by_set = learned_trials(algo, localizers, baselines, reps, base_seed, quick, sets, path)
    specs = [spec for specs in by_set.values() for spec in specs]
    set_of = {spec.trial_id: name for name, specs in by_set.items() for spec in specs}
    config = {"algo": algo, "policy": str(policy.path), "policy_config": policy.config, "reps": reps,
              "base_seed": base_seed, "quick": quick, "localizers": list(localizers),
              "baselines": list(baselines), "sets": list(sets)}
    ref = "gr" if "gr" in localizers else localizers[0]
    run_study(specs, out, jobs, name="learned", method=f"{ref}/{algo}", baseline=ref, config=config,
              progress=progress)
    trials = pd.read_csv(out / "trials.csv")
    lengths = path_lengths(pd.read_csv(out / TRAJECTORIES_CSV))
    trials["path_length_m"] = trials["trial_id"].map(lengths)
    table = learned_table(trials, set_of)
    write_json(out / "learned.json", manifest(study="learned", table=table, **config))
    write_atomic(out / "learned.md", learned_markdown(table))
    write_atomic(out / "learned.csv", pd.DataFrame(table_rows(table)).to_csv(index=False))
    learned_figure(table, out / "figures_learned" / "learned.png")
    return table
