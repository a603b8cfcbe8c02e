"""Mutation check of the core rules: each one-line bug below must make its guarding tests fail.

    .venv/bin/python tests/mutation/check.py            # every mutant
    .venv/bin/python tests/mutation/check.py --list     # their names
    .venv/bin/python tests/mutation/check.py NAME ...   # only these

The packages, the tests and pyproject.toml are copied once to a temporary folder (modification
times kept, so compiled kernels stay cached); each mutant then replaces one text, inside one named
function, of one file of that copy, runs its guarding test files there (``pytest -x``) and puts the
file back. A mutant is killed when the tests fail. The working tree is never written to.

Exit status: 0 if every mutant is killed, 1 if one survives (or the unmutated copy fails its tests),
2 for a mutant whose text is not found once in its function (the code moved: update the list).
"""

from __future__ import annotations

import argparse
import ast
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COPIED = ("dock_env", "localizers", "controllers", "experiments", "tests", "pyproject.toml")

ENV_TESTS = ("tests/dock_env/test_rules_success.py", "tests/dock_env/test_rules_drive.py")
STATS_TESTS = ("tests/experiments/test_rules_stats.py",)
CONTROLLER_TESTS = ("tests/controllers/test_rules_controllers.py",)


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str  # file, relative to the repository root
    function: str  # "name" or "Class.name": the text is replaced inside this definition only
    old: str
    new: str
    tests: tuple[str, ...]


MUTANTS = (
    # success and termination (dock_env/env.py, dock_env/specs.py)
    Mutant("success ignores the tolerance", "dock_env/env.py", "CartDockEnv.step",
           "success = stopped and within and not collision", "success = stopped and not collision", ENV_TESTS),
    Mutant("tolerance is always met", "dock_env/specs.py", "TaskSpec.within_tolerance",
           "return (abs(x_err)", "return True or (abs(x_err)", ENV_TESTS),
    Mutant("x tolerance is strict", "dock_env/specs.py", "TaskSpec.within_tolerance",
           "abs(x_err) <= self.tol_x", "abs(x_err) < self.tol_x", ENV_TESTS),
    Mutant("y tolerance ignores the sign", "dock_env/specs.py", "TaskSpec.within_tolerance",
           "abs(y_err) <= self.tol_y", "y_err <= self.tol_y", ENV_TESTS),
    Mutant("yaw tolerance is dropped", "dock_env/specs.py", "TaskSpec.within_tolerance",
           " & (abs(yaw_err) <= self.tol_yaw)", "", ENV_TESTS),
    Mutant("a stop outside the tolerance does not end the episode", "dock_env/env.py", "CartDockEnv.step",
           "terminated = collision or stopped or left_area", "terminated = collision or left_area", ENV_TESTS),
    Mutant("min_travel is ignored", "dock_env/env.py", "CartDockEnv._is_stopped",
           "if self._travelled < task.min_travel:", "if False:", ENV_TESTS),
    Mutant("a stop reads the commanded speed only", "dock_env/env.py", "CartDockEnv._is_stopped",
           "max(abs(v_cmd), abs(v)) < task.stop_speed", "abs(v_cmd) < task.stop_speed", ENV_TESTS),
    # the stop frame (dock_env/specs.py, dock_env/env.py, dock_env/geometry.py)
    Mutant("S lies past the pin", "dock_env/specs.py", "TaskSpec.stop_in_cart",
           "Pose2D(-self.stop_distance, 0.0, 0.0)", "Pose2D(self.stop_distance, 0.0, 0.0)", ENV_TESTS),
    Mutant("errors are S in R, not R in S", "dock_env/env.py", "CartDockEnv.step",
           "in_stop, in_target = relative(self.stop_world, pose), relative(self._target, pose)",
           "in_stop, in_target = relative(pose, self.stop_world), relative(pose, self._target)", ENV_TESTS),
    Mutant("relative composes in the wrong order", "dock_env/geometry.py", "relative",
           "compose(inverse(a_b), a_c)", "compose(a_c, inverse(a_b))", ENV_TESTS),
    # the drive model (dock_env/robot.py)
    Mutant("the drive has no motor lag", "dock_env/robot.py", "Drive.__init__",
           "self.gain = 1.0 if robot.motor_lag == 0 else 1.0 - math.exp(-dt / robot.motor_lag)",
           "self.gain = 1.0", ENV_TESTS),
    Mutant("the lag is integrated by Euler", "dock_env/robot.py", "Drive.__init__",
           "1.0 - math.exp(-dt / robot.motor_lag)", "dt / robot.motor_lag", ENV_TESTS),
    Mutant("the acceleration limit is dropped", "dock_env/robot.py", "Drive.respond",
           "dv = min(max((v_cmd - v) * self.gain, -self.dv_max), self.dv_max)",
           "dv = (v_cmd - v) * self.gain", ENV_TESTS),
    Mutant("commands are not clipped to v_max", "dock_env/robot.py", "Drive.limit",
           "min(max(v_cmd, -r.v_max), r.v_max)", "v_cmd", ENV_TESTS),
    # statistics and the headline (experiments/analysis/stats, experiments/reporting)
    Mutant("accuracy takes the smallest error", "experiments/analysis/stats/descriptive.py", "accuracy",
           'entry[f"max_abs_{err}"] = float(v.max())', 'entry[f"max_abs_{err}"] = float(v.min())', STATS_TESTS),
    Mutant("accuracy takes the signed error", "experiments/analysis/stats/descriptive.py", "accuracy",
           "v = np.abs(v[np.isfinite(v)])", "v = v[np.isfinite(v)]", STATS_TESTS),
    Mutant("position accuracy takes the smaller axis", "experiments/analysis/stats/descriptive.py", "accuracy",
           'entry["max_abs_position_mm"] = max(pos)', 'entry["max_abs_position_mm"] = min(pos)', STATS_TESTS),
    Mutant("successful accuracy keeps the failures", "experiments/analysis/stats/descriptive.py", "accuracy",
           '("successful", sub[sub["success"]])', '("successful", sub)', STATS_TESTS),
    Mutant("the ours column prints the paper's accuracy", "experiments/analysis/stats/presentation.py",
           "comparison_rows",
           'pos, yaw = acc.get("max_abs_position_mm"), acc.get("max_abs_yaw_err_deg")',
           'pos, yaw = paper_reference.ACCURACY_GR["position_mm"], paper_reference.ACCURACY_GR["yaw_deg"]',
           STATS_TESTS),
    Mutant("the ours column prints the paper's timing", "experiments/analysis/stats/presentation.py",
           "comparison_rows", 't = tim.get(lab, {}).get("median_ms") if lab else None',
           "t = paper_reference.TIMING_MS[a]", STATS_TESTS),
    Mutant("the ours column prints the paper's error reduction", "experiments/analysis/stats/presentation.py",
           "comparison_rows", 'ours = format_pct(e.get("mean_over_scenarios"))',
           "ours = format_pct(paper_reference.ERROR_REDUCTION[err])", STATS_TESTS),
    Mutant("the report's table shows the paper column twice", "experiments/reporting/report.py", "_comparison",
           'r["ours"], r["paper"]]', 'r["paper"], r["paper"]]', STATS_TESTS),
    Mutant("the success interval is Wald's", "experiments/analysis/stats/descriptive.py", "wilson_interval",
           "method=CI_METHOD", 'method="normal"', STATS_TESTS),
    Mutant("Holm is not monotone", "experiments/analysis/stats/inference.py", "holm",
           "np.maximum.accumulate((m - np.arange(m)) * p[order])", "(m - np.arange(m)) * p[order]", STATS_TESTS),
    # the filters' innovation and the learned policy's spec check (controllers/)
    Mutant("the EKF's innovation is not wrapped", "controllers/filters.py", "PoseEKF._update",
           "R=R, residual=residual)", "R=R, residual=np.subtract)", CONTROLLER_TESTS),
    Mutant("the pose residual is not wrapped", "controllers/filters.py", "residual",
           "d.flat[2] = _wrap(float(d.flat[2]))", "d.flat[2] = float(d.flat[2])", CONTROLLER_TESTS),
    Mutant("omega_max is not checked", "controllers/policy_io.py", "check_trained_specs",
           '"v_max": config["robot"]["v_max"],\n               "omega_max": config["robot"]["omega_max"]}',
           '"v_max": config["robot"]["v_max"]}', CONTROLLER_TESTS),
)


def function_span(source: str, qualname: str) -> tuple[int, int]:
    """Character offsets (start, end) of the definition ``qualname`` ("f" or "Class.f") in ``source``."""
    parts, body = qualname.split("."), ast.parse(source).body
    node = None
    for part in parts:
        node = next((n for n in body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
                     and n.name == part), None)
        if node is None:
            raise LookupError(f"no definition {qualname!r}")
        body = node.body
    lines = source.splitlines(keepends=True)
    start = sum(len(ln) for ln in lines[:node.lineno - 1])
    end = sum(len(ln) for ln in lines[:node.end_lineno])
    return start, end


def mutated(source: str, m: Mutant) -> str:
    start, end = function_span(source, m.function)
    part = source[start:end]
    if part.count(m.old) != 1:
        raise LookupError(f"{m.name}: the text occurs {part.count(m.old)} times in {m.path}:{m.function}, not once")
    return source[:start] + part.replace(m.old, m.new) + source[end:]


def run_tests(copy: Path, tests: tuple[str, ...]) -> tuple[int, str]:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=-m 'not slow'",
           *tests]
    proc = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True)
    first = next((ln for ln in proc.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))), "")
    return proc.returncode, first


def make_copy(into: Path) -> Path:
    copy = into / "tree"
    copy.mkdir()
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, copy / name, symlinks=True, copy_function=shutil.copy2,
                            ignore=shutil.ignore_patterns(".pytest_cache", "*.pyc"))
        else:
            shutil.copy2(src, copy / name)
    where = subprocess.run([sys.executable, "-c", "import dock_env, experiments; print(dock_env.__file__)"],
                           cwd=copy, capture_output=True, text=True, check=True).stdout.strip()
    if not Path(where).resolve().is_relative_to(copy.resolve()):
        raise RuntimeError(f"the copy imports dock_env from {where}, not from {copy}")
    return copy


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="run only the mutants with these names (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    args = parser.parse_args(argv)
    if args.list:
        for m in MUTANTS:
            print(f"{m.name}  [{m.path}:{m.function}]")
        return 0
    unknown = set(args.names) - {m.name for m in MUTANTS}
    if unknown:
        parser.error(f"unknown mutants: {', '.join(sorted(unknown))}; see --list")
    chosen = [m for m in MUTANTS if not args.names or m.name in args.names]
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="cartdock-mutation-") as tmp:
        copy = make_copy(Path(tmp))
        for m in chosen:  # every text must be found before anything runs
            mutated((copy / m.path).read_text(), m)
        guards = tuple(dict.fromkeys(t for m in chosen for t in m.tests))
        code, first = run_tests(copy, guards)
        if code != 0:
            print(f"the unmutated copy fails its guarding tests ({first or f'exit {code}'}): nothing to check")
            return 1
        survivors = []
        for k, m in enumerate(chosen, start=1):
            target = copy / m.path
            original, stat = target.read_text(), target.stat()
            target.write_text(mutated(original, m))
            try:
                code, first = run_tests(copy, m.tests)
            finally:
                target.write_text(original)
                os.utime(target, ns=(stat.st_atime_ns, stat.st_mtime_ns))
            killed = code != 0
            if not killed:
                survivors.append(m)
            verdict = f"killed by {first.split(' - ')[0].removeprefix('FAILED ')}" if killed and first else (
                f"killed (exit {code})" if killed else "SURVIVED")
            print(f"[{k:2d}/{len(chosen)}] {m.name}: {verdict}", flush=True)
    n = len(chosen)
    print(f"\n{n - len(survivors)} of {n} mutants killed in {time.monotonic() - started:.0f} s")
    for m in survivors:
        print(f"  survived: {m.name} ({m.path}:{m.function}: {m.old!r} -> {m.new!r})")
    return 1 if survivors else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except LookupError as exc:
        print(f"mutation list out of date: {exc}", file=sys.stderr)
        sys.exit(2)
