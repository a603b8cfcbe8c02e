"""The learned policy against PID, raw and EKF-filtered (``cartdock learned``).

A thin layer over the shared study runner (`experiments.studies.run`, `experiments.studies.parts`):
every controller meets the very same trials (scenario, start offset, seed), so the comparison is
paired, and the results folder has the paper study's layout (``trials.csv``, ``trajectories.csv``,
``summary*.json`` with the statistics, ``figures*/``, ``report.html``).

Trial sets (``TRIAL_SETS``, each a function of a `SetRequest` and the controller labels returning
`protocol.TrialSpec` lists):

| set          | scenarios              | start offsets                                | lidar        | drive        |
|--------------|------------------------|----------------------------------------------|--------------|--------------|
| `paper`      | SC, SW, DC, TW         | the paper's (+50 mm, +10 deg), (-50, -10), 0 | default      | default      |
| `hard`       | SC, SW, DC, TW, random | 3 drawn within +-100 mm, +-20 deg            | `HARD_LIDAR` | default      |
| `worn`       | as `hard`, same seeds  | as `hard`                                    | `HARD_LIDAR` | `WORN_ROBOT` |
| `robustness` | each family's (`experiments.studies.robustness.families`: 17 or a subset; with the prior) |
| `realism`    | as `paper`, same seeds | as `paper`                                   | `paper` prof.| default      |
| `realism_prior` | as `realism`     | as `paper`                                   | as `realism` | default      |
| `worn_harsh` | as `paper`, same seeds | as `paper`                                   | default      | harsh (below)|

times ``reps`` (3: 36 / 45 / 45 / 36 / 36 / 36 trials per localizer and controller); the
robustness set has the suite's 16 draws per family (272 for all 17; 2 per family with ``quick``)
whatever ``reps``. The default sets are `DEFAULT_SETS` (paper, hard, worn). Trials are told apart
by trial id, not by their condition column.

`realism`: the `paper` realism profile (`dock_env.realism`: rotating scans, 5 Hz control, 155 ms
latency, mixed pixels, incidence effects, mount errors), de-skewed, prior-free; `realism_prior`:
the same trials with the navigation prior; `worn_harsh`: the drive `HARSH_WORN_ROBOT`. A policy
trained at 0.1 s only cannot bind at 5 Hz (ValueError naming ``TaskSpec.control_dt``): give the
realism sets a policy trained across control periods (`controllers.learned`); a policy that
cannot bind to a set's envs has no rows in it (`binds_in_set`), the others run as usual.

Policies. Any number of saved policies, estimate or scan observation (`parse_policies`:
``shipped``, ``PATH`` or ``LABEL=PATH``), meet the baselines on the same trials; the shipped one
is controller ``ALGO``, another ``ALGO@LABEL`` (`protocol.TrialSpec.policy_label`), in ids, in
``trials.csv`` and in the tables. Each policy's training record and median ms per ``predict``
(`experiments.studies.learned.policy_record`) join the table. A residual policy (PID's command plus a learned
correction) also brings its base PID alone, controller ``pid@base`` (``pid@LABEL.base``): PID with
the parameters the policy runs on, so the tables tell what the learning adds from what a retuned
PID gives (`residual_base_entry`; with ``pid`` among the baselines). On the realism sets each
estimate policy also runs on the EKF belief, controller ``ALGO+ekf`` (`FILTERED_POLICY_SETS`).

On top of the shared summaries it writes, per set, localizer and controller:
``learned.json``, ``learned.md`` and ``learned.csv`` with the success rate and its Wilson 95 %
interval (`experiments.analysis.stats.wilson_interval`), the collision rate, the stop-error spread (sample
sd of x, y, yaw over the successful trials), the median time to stop and the median path length
(sum of the true positions' step lengths, successful trials), and ``figures_learned/learned.png``.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dock_env import PAPER_SCENARIOS
from experiments.analysis.stats import wilson_interval
from experiments.runner.files import write_atomic
from experiments.studies.learned import DEFAULT_SETS

BASELINES = ("pid", "pid+ekf", "graceful")
#: A worn, loaded drive harsher than the worn set's and the robustness suite's ``worn_drive`` family
#: (issue 25's figures): a 3 % odometry scale error as one sigma per episode, odometry noise of 20 mm/s
#: and 20 mrad/s, a 0.15 s motor lag, 0.25 m/s^2 acceleration and 120 kg (assumed figures for a
#: worn drive carrying a load; CartDock's defaults are 0.5 %, 5 mm/s, 5 mrad/s, 0.05 s, 0.5 m/s^2, 60 kg).
HARSH_WORN_ROBOT: dict = {"odom_scale_sigma": 0.03, "odom_v_sigma": 0.02, "odom_omega_sigma": 0.02,
                          "motor_lag": 0.15, "accel_max": 0.25, "mass": 120.0}
HARD_SCENARIOS = (*PAPER_SCENARIOS, "random")
SHIPPED = "shipped"  # the --policy word for the shipped policy
#: The sets where each estimate policy also runs on the EKF belief (controller ``ALGO+ekf``, its
#: residual PID on the same belief), beside ``pid+ekf``: under the paper profile GR's raw estimates
#: of the far rail ends are biased in TW (walls behind the cart), which the EKF's odometry model smooths.
REALISM_SETS = ("realism", "realism_prior")  # the sets under the paper realism profile (5 Hz)
FILTERED_POLICY_SETS = REALISM_SETS
POLICY_FILTER = "ekf"


@dataclass(frozen=True)
class SetRequest:
    """What a trial set is built from: the localizers, repetitions, seed, ``quick`` and the
    robustness families (the protocol sets ignore ``families``, the robustness set ``reps``)."""

    localizers: tuple[str, ...]
    reps: int
    base_seed: int
    quick: bool
    families: tuple[str, ...]


TrialSet = Callable[[SetRequest, Sequence[str]], list]  # (request, controller labels) -> TrialSpecs


def _protocol_set(condition: str, scenarios: Sequence[str]) -> TrialSet:
    def build(request: SetRequest, controllers_: Sequence[str]) -> list:
        from experiments.runner.conditions import build_trials

        paper, quick = condition == "paper", request.quick
        return build_trials(localizers=request.localizers, controllers_=controllers_, scenarios=scenarios,
                            reps=(2 if paper else 1) if quick else request.reps, base_seed=request.base_seed,
                            condition=condition, starts=1 if quick else None if paper else 3)

    build.__doc__ = f"the {condition!r} condition of experiments.runner.trial over {', '.join(scenarios)}"
    return build


def _robustness_set(request: SetRequest, controllers_: Sequence[str]) -> list:
    """`experiments.studies.robustness.families.suite_trials` of ``request.families``: DEFAULT_N draws per family
    (QUICK_N with ``quick``; ``reps`` does not apply), with the navigation prior, as ``cartdock
    robustness`` runs them."""
    from experiments.studies.robustness import DEFAULT_N, QUICK_N
    from experiments.studies.robustness.families import suite_trials

    methods = [f"{loc}/{ctrl}" for loc in request.localizers for ctrl in controllers_]
    return suite_trials(request.families, methods, QUICK_N if request.quick else DEFAULT_N, request.base_seed)


def _paper_trials(request: SetRequest, controllers_: Sequence[str], **kwargs) -> list:
    from experiments.runner.conditions import build_trials

    return build_trials(localizers=request.localizers, controllers_=controllers_, scenarios=PAPER_SCENARIOS,
                        reps=2 if request.quick else request.reps, base_seed=request.base_seed, condition="paper",
                        starts=1 if request.quick else None, **kwargs)


def _realism_set(prior: bool) -> TrialSet:
    def build(request: SetRequest, controllers_: Sequence[str]) -> list:
        specs = _paper_trials(request, controllers_, profile="paper", deskew=True)
        return [replace(spec, prior=True) for spec in specs] if prior else specs

    build.__doc__ = (f"the paper protocol's trials under the paper realism profile, de-skewed, "
                     f"{'with' if prior else 'without'} the navigation prior (the paper set's seeds: paired)")
    return build


def _worn_harsh_set(request: SetRequest, controllers_: Sequence[str]) -> list:
    """The paper protocol's trials (same seeds) with the drive of `HARSH_WORN_ROBOT` (variant ``worn_harsh``)."""
    from experiments.runner import env_overrides

    text = env_overrides.encode(robot=HARSH_WORN_ROBOT)
    return [replace(spec, variant="worn_harsh", env_overrides=text) for spec in _paper_trials(request, controllers_)]


TRIAL_SETS: dict[str, TrialSet] = {"paper": _protocol_set("paper", PAPER_SCENARIOS),
                                   "hard": _protocol_set("hard", HARD_SCENARIOS),
                                   "worn": _protocol_set("worn", HARD_SCENARIOS),
                                   "robustness": _robustness_set,
                                   "realism": _realism_set(prior=False),
                                   "realism_prior": _realism_set(prior=True),
                                   "worn_harsh": _worn_harsh_set}


@dataclass(frozen=True)
class PolicyEntry:
    """A compared policy: ``label`` ("" for the shipped one) and its model zip (None: the shipped one)."""

    label: str
    path: str | None


def parse_policies(texts: Sequence[str]) -> list[PolicyEntry]:
    """``--policy`` values, each ``shipped``, ``PATH`` or ``LABEL=PATH`` (default label: the zip's
    stem), into entries; no values: the shipped policy. Labels must be unique names (letters,
    digits, '_', '.')."""
    entries = []
    for text in texts or [SHIPPED]:
        label, eq, path = str(text).partition("=")
        if not eq:
            label, path = "", str(text)
        if not eq and path == SHIPPED:
            entries.append(PolicyEntry("", None))
            continue
        label = label if eq else Path(path).stem
        if not path or not label or not label.replace("_", "").replace(".", "").isalnum():
            raise ValueError(f"--policy {text!r}: give LABEL=PATH with a LABEL of letters, digits, '_' or '.' "
                             f"(or {SHIPPED!r} for the shipped policy)")
        entries.append(PolicyEntry(label, path))
    labels = [e.label for e in entries]
    repeated = sorted({label or SHIPPED for label in labels if labels.count(label) > 1})
    if repeated:
        raise ValueError(f"--policy: {', '.join(repeated)} given twice; label each policy (LABEL=PATH)")
    return entries


def residual_base_entry(algo: str, policy: PolicyEntry) -> PolicyEntry | None:
    """For a residual policy (`controllers.learned.ResidualAction`), the entry of its base PID alone
    (controller ``pid`` with the policy's ``residual_base`` parameters, `controllers.registry`):
    label ``base`` for the shipped policy, ``LABEL.base`` for another; None for a plain policy.
    That baseline shows what the learned correction adds to the PID it sits on."""
    from controllers import policy_io

    zip_path = policy_io.resolve_policy_path(algo, policy.path)
    if not policy_io.read_config(zip_path, algo).get("residual"):
        return None
    return PolicyEntry(f"{policy.label}.base" if policy.label else "base", str(zip_path))


def set_task(name: str):
    """The `TaskSpec` of a trial set's envs (the realism sets': the paper profile's 5 Hz loop)."""
    from dock_env import TaskSpec
    from dock_env.realism import realism_kwargs

    return realism_kwargs("paper")["task"] if name in REALISM_SETS else TaskSpec()


def binds_in_set(algo: str, policy: PolicyEntry, name: str) -> bool:
    """Whether ``policy`` binds to the envs of set ``name`` (their control period); one that does not
    (trained at 0.1 s only, in a realism set) has no rows in that set, nor does its base PID."""
    from controllers import policy_io
    from controllers.base import EnvBinding
    from dock_env import RobotSpec

    zip_path = policy_io.resolve_policy_path(algo, policy.path)
    config = policy_io.read_config(zip_path, algo)
    robot = RobotSpec(v_max=config["robot"]["v_max"], omega_max=config["robot"]["omega_max"])
    try:
        policy_io.check_trained_specs(config, zip_path, EnvBinding.from_specs(set_task(name), robot))
    except ValueError:
        return False
    return True


def _estimate_policy(algo: str, policy: PolicyEntry) -> bool:
    from controllers import policy_io

    zip_path = policy_io.resolve_policy_path(algo, policy.path)
    return policy_io.read_config(zip_path, algo).get("observation", "estimate") == "estimate"


def learned_trials(algo: str = "ppo", localizers: Sequence[str] = ("oracle", "gr"),
                   baselines: Sequence[str] = BASELINES, reps: int = 3, base_seed: int = 0,
                   quick: bool = False, sets: Sequence[str] = DEFAULT_SETS,
                   policies: Sequence[PolicyEntry] = (PolicyEntry("", None),),
                   families: Sequence[str] | None = None) -> dict[str, list]:
    """``{set: trials}``: the PID baselines and each learned policy (controller ``algo``, a labelled
    one as ``ALGO@LABEL``) on each trial set, all on the same trials; ``families``: the robustness
    set's (default: all)."""
    from experiments.studies.robustness.families import FAMILIES

    unknown = sorted(set(sets) - set(TRIAL_SETS))
    if unknown or not sets:
        raise ValueError(f"unknown trial set(s) {unknown or '(none given)'}; valid: {', '.join(TRIAL_SETS)}")
    if families is not None and "robustness" not in sets:
        raise ValueError("families choose robustness families: add the trial set 'robustness'")
    request = SetRequest(tuple(localizers), reps, base_seed, quick, tuple(FAMILIES if families is None else families))
    out = {}
    for name in sets:
        specs = TRIAL_SETS[name](request, list(baselines)) if baselines else []
        for policy in policies:
            if not binds_in_set(algo, policy, name):
                continue
            specs += [replace(spec, controller_path=policy.path or "", policy_label=policy.label)
                      for spec in TRIAL_SETS[name](request, [algo])]
            if name in FILTERED_POLICY_SETS and _estimate_policy(algo, policy):
                specs += [replace(spec, controller_path=policy.path or "", policy_label=policy.label)
                          for spec in TRIAL_SETS[name](request, [f"{algo}+{POLICY_FILTER}"])]
            base = residual_base_entry(algo, policy)
            if base is not None and "pid" in baselines:
                specs += [replace(spec, controller_path=base.path, policy_label=base.label)
                          for spec in TRIAL_SETS[name](request, ["pid"])]
        out[name] = specs
    return out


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
    """{set: {localizer: {controller: stats, plus "by_scenario": {scenario: success rate}}}} ("by_family"
    instead for the robustness set's trials, which all name a variant: its families); ``trials`` needs a
    ``path_length_m`` column; ``set_of`` maps trial id -> set name."""
    df = trials[trials["trial_id"].isin(set_of)].copy()
    df["set"] = df["trial_id"].map(set_of)
    df["success"], df["collided"] = _flag(df["success"]), _flag(df["collided"])
    out: dict = {}
    variants = (df["variant"].astype(object).fillna("").astype(str) if "variant" in df
                else pd.Series("", index=df.index))
    for (name, localizer, controller), g in df.groupby(["set", "localizer", "controller"], sort=False):
        stats = controller_stats(g)
        by_family = name == "robustness" and variants[g.index].ne("").all()  # by family, not by scene
        column = variants[g.index] if by_family else g["scenario"]
        stats["by_family" if by_family else "by_scenario"] = {
            str(s): float(c["success"].mean()) for s, c in g.groupby(column, sort=False)}
        out.setdefault(str(name), {}).setdefault(str(localizer), {})[str(controller)] = stats
    order = list(dict.fromkeys(set_of.values()))  # sets in the order given, controllers by name
    return {name: {loc: dict(sorted(by_ctrl.items())) for loc, by_ctrl in out[name].items()}
            for name in order if name in out}


def table_rows(table: dict) -> list[dict]:
    """One flat row per set, localizer and controller (the CSV)."""
    return [{"set": name, "localizer": loc, "controller": ctrl,
             **{k: v for k, v in stats.items() if k not in ("by_scenario", "by_family")}}
            for name, by_loc in table.items() for loc, by_ctrl in by_loc.items() for ctrl, stats in by_ctrl.items()]


def _number(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def learned_markdown(table: dict) -> str:
    lines = []
    for name, by_loc in table.items():
        lines += [f"### set `{name}`", "",
                  "| localizer | controller | success (n) | 95 % CI | collisions | sd x mm | sd y mm | sd yaw deg "
                  "| median time to stop s | median path m | by scenario (or family) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for localizer, by_ctrl in by_loc.items():
            for controller, s in by_ctrl.items():
                breakdown = s.get("by_scenario") or s["by_family"]
                scenarios = " ".join(f"{sc} {100 * r:.0f}" for sc, r in breakdown.items())
                lines.append(
                    f"| {localizer} | {controller} | {100 * s['success_rate']:.1f} % ({s['successes']}/{s['n']}) "
                    f"| {100 * s['ci_low']:.1f}-{100 * s['ci_high']:.1f} % | {100 * s['collision_rate']:.0f} % "
                    f"| {_number(s['sd_x_err_mm'], '.2f')} | {_number(s['sd_y_err_mm'], '.2f')} "
                    f"| {_number(s['sd_yaw_err_deg'], '.3f')} | {_number(s['median_time_to_stop_s'], '.1f')} "
                    f"| {_number(s['median_path_length_m'], '.3f')} | {scenarios} |")
        lines.append("")
    lines.append("Success: Wilson 95 % interval. Spread (sample sd of the stop errors in S), time to stop and "
                 "path length (medians) over the successful trials; by scenario (robustness: by family): success %.")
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


def policies_markdown(policies: dict) -> str:
    """The compared policies: observation, training timesteps and wall time, ms per ``predict``."""
    lines = ["| policy | observation | path | timesteps | training wall time | ms per predict |",
             "|---|---|---|---|---|---|"]
    for method, p in policies.items():
        wall = p["training"].get("wall_time_s")
        lines.append(f"| {method} | {p['observation']} | `{p['path']}` | {p['training'].get('timesteps', '-')} "
                     f"| {'-' if wall is None else f'{wall / 60:.1f} min'} | {p['predict_ms']:.2f} |")
    return "\n".join(lines) + "\n"
