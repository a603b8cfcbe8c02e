"""The study runner: Ctrl-C, resuming, refusing a folder made differently, wall times, outputs."""

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments import cli, studies
from experiments.reporting import report
from experiments.runner.conditions import build_trials
from experiments.runner.manifest import LOCK_FILE
from experiments.runner.outputs import TRIAL_OUTPUTS
from experiments.runner.run import run_trials
from experiments.runner.store import clear_results, pending_trials, written_outputs

ROOT = Path(__file__).resolve().parents[2]
SAVED_LINE = re.compile(r"^(\d+)/(\d+) trials saved in (.+); re-run the same command to resume$")


# ------------------------------------------------------------------------------ processes
def _processes() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of every process (psutil if installed, else /proc)."""
    try:
        import psutil
    except ImportError:
        table = {}
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            table[int(entry.name)] = (ppid, cmdline)
        return table
    table = {}
    for proc in psutil.process_iter(["ppid", "cmdline"]):
        table[proc.pid] = (proc.info["ppid"] or 0, " ".join(proc.info["cmdline"] or []))
    return table


def _descendants(pid: int) -> set[int]:
    table, found, frontier = _processes(), set(), {pid}
    while frontier:
        frontier = {p for p, (ppid, _) in table.items() if ppid in frontier} - found
        found |= frontier
    return found


def _running_in(out: Path) -> list[int]:
    """Processes whose command line names ``out`` (the driver and its forked workers do)."""
    return [p for p, (_, cmdline) in _processes().items() if str(out) in cmdline and p != os.getpid()]


# ------------------------------------------------------------------------------ interrupting
def _start(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "experiments.cli", "paper", "--out", str(out), "--no-progress", *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for_trials(proc: subprocess.Popen, out: Path, count: int, timeout: float = 180.0) -> None:
    """Until ``count`` trials are saved (0: until the manifest exists, i.e. the run is starting)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        saved = len(list((out / "trials").glob("*.json")))
        if (saved >= count) if count else (out / "manifest.json").exists():
            return
        assert proc.poll() is None, f"the run ended before it was interrupted: {proc.communicate()}"
        time.sleep(0.02)
    raise AssertionError(f"{count} trials not saved within {timeout} s")


def _interrupt(out: Path, *, group: bool, after_trials: int, delay: float = 0.0, extra=(), total: int = 72) -> dict:
    """Run ``cartdock paper`` into ``out``, SIGINT it, check how it ended; returns what it saved."""
    proc = _start(out, *extra)
    try:
        _wait_for_trials(proc, out, after_trials)
        time.sleep(delay)
        children = _descendants(proc.pid)
        sent = time.monotonic()
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        try:
            stdout, stderr = proc.communicate(timeout=60)  # pipes close once every process holding them ended
        except subprocess.TimeoutExpired:
            pytest.fail(f"no exit within 60 s of SIGINT (group={group}): the run hangs")
        elapsed = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    match = SAVED_LINE.match(lines[0])
    assert match and Path(match.group(3)) == out, lines[0]
    if after_trials and "--jobs" not in extra:
        assert len(children) >= 2, children  # the two workers were there to be stopped
    left = _running_in(out)
    assert not left, f"processes of the run outlived it: {left} (its children were {sorted(children)})"
    assert not list(out.rglob("*.tmp")), "a temporary file was left behind"
    files = list((out / "trials").glob("*.json"))
    for path in files:  # every saved trial is complete
        assert json.loads(path.read_text())["row"]["trial_id"] == path.stem
    saved = int(match.group(1))
    assert saved == len(files) and int(match.group(2)) == total
    # it stopped rather than running on: a run that ignored SIGINT would save all its trials
    # (how fast it stops is measured, not asserted: these machines are shared and noisy)
    assert saved < total, f"all {total} trials ran despite SIGINT ({elapsed:.1f} s to exit)"
    return {"saved": saved, "elapsed": elapsed, "stdout": stdout}


@pytest.mark.parametrize("group", [False, True], ids=["main-only", "process-group"])
@pytest.mark.parametrize("after_trials", [0, 1, 6])
def test_sigint_stops_the_study_cleanly(tmp_path, group, after_trials):
    _interrupt(tmp_path / "run", group=group, after_trials=after_trials)


def test_sigint_stops_a_serial_study_too(tmp_path):
    _interrupt(tmp_path / "run", group=True, after_trials=2, extra=("--jobs", "1"))


@pytest.mark.slow
@pytest.mark.parametrize("group", [False, True], ids=["main-only", "process-group"])
def test_sigint_twenty_times_at_random_moments(tmp_path, group):
    rng = random.Random(1234 + group)
    for k in range(20):
        _interrupt(tmp_path / f"run{k}", group=group, after_trials=rng.randint(0, 12), delay=rng.uniform(0, 0.5))


def test_an_interrupted_study_resumes_and_reports_both_parts(tmp_path):
    out = tmp_path / "run"
    saved = _interrupt(out, group=False, after_trials=3, extra=("--quick",), total=16)["saved"]
    assert 3 <= saved < 16
    assert cli.main(["paper", "--out", str(out), "--quick", "--seed", "1", "--no-progress"]) == 2  # other seeds
    proc = subprocess.run([sys.executable, "-m", "experiments.cli", "paper", "--out", str(out), "--quick",
                           "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert f"ran {16 - saved} of 16 trials in " in proc.stdout
    assert f"({saved} already saved" in proc.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert [r["status"] for r in manifest["runs"]] == ["interrupted", "done"]
    assert [r["trials_run"] for r in manifest["runs"]] == [saved, 16 - saved]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials_run_this_run"] == 16 - saved and summary["study_trials"] == 16
    assert summary["wall_time_s"] == pytest.approx(sum(r["wall_time_s"] for r in manifest["runs"]))
    assert summary["wall_time_s"] > summary["wall_time_this_run_s"] > 0


# ------------------------------------------------------------------------------ resuming
@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished reduced paper study (16 trials) and what its closing message said."""
    out = tmp_path_factory.mktemp("done") / "paper"
    proc = subprocess.run([sys.executable, "-m", "experiments.cli", "paper", "--out", str(out), "--quick",
                           "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout


def _state(out: Path) -> dict:
    """The results files' modification times (the lock, which every run takes, aside)."""
    return {p.relative_to(out): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != LOCK_FILE}


def test_the_closing_message_lists_every_file_written(done):
    out, stdout = done
    assert "ran 16 of 16 trials in " in stdout and "(0 already saved" in stdout
    listed = stdout.strip().splitlines()[-1]
    for name in ("manifest.json", "trials/", "trials.csv", "trajectories.csv", "summary.json", "figures/",
                 "report.html", "report.md"):
        assert name in listed
    assert listed.endswith(", ".join(written_outputs(out, (*TRIAL_OUTPUTS, *studies.get('paper').outputs))))


def test_every_file_in_a_results_folder_is_in_the_outputs_table(done):
    out, _ = done
    names = [o.pattern for o in (*TRIAL_OUTPUTS, *studies.get("paper").outputs)]
    assert report.REPORT_HTML in names and report.REPORT_MD in names
    matched = {p for pattern in names for p in out.glob(pattern)}
    assert {p for p in out.rglob("*") if p.is_file()} - {out / LOCK_FILE} == matched  # --force keeps the lock


def test_every_study_lists_its_outputs_with_a_line_each():
    for name in studies.names():
        study = studies.get(name)
        assert study.name == name and study.summary
        assert all(o.pattern and o.what for o in study.outputs), name


@pytest.mark.parametrize("argv, differs", [
    (["paper", "--seed", "1"], "base_seed 0 -> 1"),
    (["filters"], "study paper -> filters"),
])
def test_resuming_into_a_folder_made_differently_is_refused(done, capsys, argv, differs):
    out, _ = done
    before = _state(out)
    assert cli.main([*argv, "--out", str(out), "--quick", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cartdock: error: ") and differs in err[0], err
    assert "--force" in err[0]
    assert _state(out) == before  # nothing rerun, nothing rewritten


def test_a_finished_study_is_extended_keeping_its_saved_trials(done, tmp_path, capsys):
    """More localizers, controllers or repetitions: the saved trials are kept, only the new ones run,
    and the manifest records the extension; the extended folder equals one made in one go."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(done[0], out)
    before = {p.name: p.read_bytes() for p in (out / "trials").glob("*.json")}
    assert cli.main(["paper", "--out", str(out), "--quick", "--no-progress", "--localizer", "oracle"]) == 0
    captured = capsys.readouterr()
    assert "ran 8 of 24 trials" in captured.out and "extending the study" in captured.err
    after = {p.name: p.read_bytes() for p in (out / "trials").glob("*.json")}
    assert {k: after[k] for k in before} == before and len(after) == 24
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["runs"][-1]["extended_from"] == 16 and manifest["n_trials"] == 24


def test_a_second_run_into_a_folder_in_use_is_refused_naming_the_holder(tmp_path):
    from experiments.runner.manifest import folder_lock

    with folder_lock(tmp_path):
        code = ("import sys; from experiments import cli; "
                f"sys.exit(cli.main(['paper', '--out', {str(tmp_path)!r}, '--quick', '--no-progress']))")
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert f"is in use by pid {os.getpid()}" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "manifest.json").exists()


def test_the_folder_lock_is_released_when_its_holder_is_killed(tmp_path):
    from experiments.runner.manifest import folder_lock

    code = (f"from pathlib import Path; from experiments.runner.manifest import folder_lock\n"
            f"with folder_lock(Path({str(tmp_path)!r})):\n    print('held', flush=True); input()\n")
    holder = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(ValueError, match="is in use by pid"), folder_lock(tmp_path):
        pass
    holder.kill()
    holder.wait()
    with folder_lock(tmp_path):  # the kernel released the kill -9'd holder's lock
        pass


def test_a_folder_from_before_a_trial_field_was_added_resumes(done, tmp_path, capsys):
    """A results folder written before `TrialSpec` had its newest fields (the manifest's trial list
    and every trial file's spec without them) is the same study: it resumes, running nothing."""
    import shutil

    out = tmp_path / "older"
    shutil.copytree(done[0], out)
    newest = ("policy_label", "prior", "env_overrides", "variant")
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["trials"] = [{k: v for k, v in t.items() if k not in newest} for t in manifest["trials"]]
    (out / "manifest.json").write_text(json.dumps(manifest))
    for path in (out / "trials").glob("*.json"):
        trial = json.loads(path.read_text())
        trial["spec"] = {k: v for k, v in trial["spec"].items() if k not in newest}
        path.write_text(json.dumps(trial))
    assert cli.main(["paper", "--out", str(out), "--quick", "--no-progress"]) == 0
    assert "ran 0 of 16 trials" in capsys.readouterr().out


def test_a_no_op_rerun_keeps_the_total_wall_time(done, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(done[0], out)
    first = json.loads((out / "summary.json").read_text())
    summary = studies.run("paper", out=out, quick=True, jobs=2)
    assert summary["trials_run_this_run"] == 0 and summary["runs"] == 2
    assert summary["wall_time_s"] == pytest.approx(first["wall_time_s"] + summary["wall_time_this_run_s"])
    assert summary["wall_time_s"] > summary["wall_time_this_run_s"]
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["wall_time_s"] == pytest.approx(summary["wall_time_s"])
    manifest = json.loads((out / "manifest.json").read_text())
    assert [r["trials_run"] for r in manifest["runs"]] == [16, 0]
    assert all(r["git_commit"] for r in manifest["runs"])


def test_force_starts_over_with_the_new_settings(done, tmp_path, capsys):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(done[0], out)
    (out / "notes.txt").write_text("mine")
    assert cli.main(["paper", "--out", str(out), "--quick", "--no-progress", "--seed", "1", "--force"]) == 0
    assert "ran 16 of 16 trials in " in capsys.readouterr().out
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["config"]["base_seed"] == 1 and len(manifest["runs"]) == 1
    seeds = {json.loads(p.read_text())["spec"]["seed"] for p in (out / "trials").glob("*.json")}
    assert seeds == {s.seed for s in build_trials(reps=2, base_seed=1, starts=1)}
    assert (out / "notes.txt").read_text() == "mine"  # --force deletes only the study's own files


def test_clear_results_deletes_only_the_tables_files(tmp_path):
    for name in ("manifest.json", "trials/a.json", "trials/.a.json.x.tmp", "summary_hard.json", "figures/x.png",
                 "report.md", "figures/readme.txt", "other.csv"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("x")
    assert clear_results(tmp_path, (*TRIAL_OUTPUTS, *studies.get("filters").outputs)) == 6
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert left == ["figures/readme.txt", "other.csv"]
    assert not (tmp_path / "trials").exists()


def test_saved_trials_of_another_spec_are_refused(tmp_path):
    specs = build_trials(localizers=["oracle"], controllers_=["pid"], reps=1, scenarios=["SC"])[:2]
    run_trials(specs, tmp_path, progress=False)
    assert pending_trials(specs, tmp_path) == []
    other_seed = build_trials(localizers=["oracle"], controllers_=["pid"], reps=1, scenarios=["SC"], base_seed=7)[:2]
    with pytest.raises(ValueError, match=r"made for another trial \(seed differ"):
        run_trials(other_seed, tmp_path, progress=False)


def test_a_folder_with_trials_but_no_manifest_is_refused(tmp_path, capsys):
    (tmp_path / "trials").mkdir()
    (tmp_path / "trials" / "paper-SC-gr-pid-s0-r0.json").write_text("{}")
    assert cli.main(["paper", "--out", str(tmp_path), "--quick", "--no-progress"]) == 2
    assert "no manifest.json" in capsys.readouterr().err
