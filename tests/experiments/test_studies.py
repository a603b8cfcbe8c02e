"""The table of studies: a third party's study registers and runs like a built-in one, options are
checked, and a localizer's parameters reach its factory from the command line."""

import argparse
import math
from importlib import metadata

import pytest

from experiments import cli, studies
from experiments.runner.outputs import Output
from experiments.runner.spec import TrialSpec, canonical_params
from experiments.studies.paper import paper_trials


class TwoOracleTrials:
    """A third party's study: two oracle trials in SC, success counted."""

    name = "mine"
    summary = "two oracle trials, for a test"
    outputs = (Output("mine.txt", "how many docked"),)

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--offset-mm", type=float, default=0.0, help="lateral start offset, mm")

    def trials(self, options):
        return [TrialSpec("paper", "SC", "oracle", "pid", 0, options.offset_mm / 1000, 0.0, rep, 1000 + rep)
                for rep in range(2)]

    def config(self, options):
        return {"offset_mm": options.offset_mm}

    def analyse(self, trials, out, options, timing):
        docked = int(trials["success"].sum())
        (out / "mine.txt").write_text(f"{docked}\n")
        return {"docked": docked}

    def headline(self, summary):
        return f"docked {summary['docked']} of 2"

    def report(self, doc, out):
        doc.h(2, "Mine")
        doc.p((out / "mine.txt").read_text())


@pytest.fixture
def fresh_table(monkeypatch):
    """The studies' table built anew (and dropped after), so a registration stays in this test."""
    monkeypatch.setattr(studies, "_table", None)


def test_a_registered_study_runs_like_a_built_in_one(fresh_table, tmp_path):
    studies.register("mine", TwoOracleTrials)
    assert "mine" in studies.names() and studies.catalog()["mine"] == TwoOracleTrials.summary
    summary = studies.run("mine", out=tmp_path, offset_mm=20.0)
    assert summary["docked"] == 2 and summary["study_trials"] == 2
    assert (tmp_path / "mine.txt").read_text() == "2\n"
    assert "<h2>Mine</h2>" in (tmp_path / "report.html").read_text()
    with pytest.raises(ValueError, match="made differently.*offset_mm 20.0 -> 5.0"):
        studies.run("mine", out=tmp_path, offset_mm=5.0)


def test_an_installed_distributions_study_is_a_command(fresh_table, monkeypatch, tmp_path, capsys):
    entry = metadata.EntryPoint("mine", f"{__name__}:TwoOracleTrials", studies.ENTRY_POINT_GROUP)
    real = metadata.entry_points
    monkeypatch.setattr(metadata, "entry_points",
                        lambda **kw: [entry] if kw.get("group") == studies.ENTRY_POINT_GROUP else real(**kw))
    assert "mine" in studies.catalog()  # listed before any study module is imported
    assert cli.main(["mine", "--out", str(tmp_path), "--offset-mm", "10", "--no-progress", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "docked 2 of 2" in out and "ran 2 of 2 trials" in out and "mine.txt" in out


def test_unknown_options_and_studies_are_named():
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['rep'\] of study 'paper'; valid: .*reps"):
        studies.options_for(studies.get("paper"), rep=2)
    with pytest.raises(ValueError, match="unknown study 'papers'; valid: paper, filters"):
        studies.get("papers")


def test_localizer_params_make_a_method_of_their_own_and_reach_the_factory():
    from dock_env.localization_stage import localization_stage
    from experiments.runner.conditions import make_env

    specs = paper_trials(quick=True, localizers=["gr"], localizer_params=["votes=8", " prior_gate = 2.0 "][:1])
    labels = sorted({s.localizer_label for s in specs})
    assert labels[:2] == ["cl", "gr"] and labels[2].startswith("gr@p") and len(specs) == 24
    tuned = [s for s in specs if s.localizer_params]
    assert len(tuned) == 8 and {s.localizer_params for s in tuned} == {"votes=8"}
    baseline = {(s.scenario, s.rep): s.seed for s in specs if s.localizer_label == "gr"}
    assert all(baseline[(s.scenario, s.rep)] == s.seed for s in tuned)  # paired: the same draws
    env = make_env(tuned[0])
    assert localization_stage(env).localizer.params.votes == 8
    env.close()


def test_bad_localizer_params_are_refused_naming_the_key():
    with pytest.raises(ValueError, match="parameter 'vote'; valid keys: .*votes"):
        paper_trials(quick=True, localizers=["gr"], localizer_params=["vote=8"])
    with pytest.raises(ValueError, match="votes='eight': expected an int"):
        paper_trials(quick=True, localizers=["gr"], localizer_params=["votes=eight"])
    with pytest.raises(ValueError, match="none given"):
        paper_trials(quick=True, localizer_params=["votes=8"])
    assert canonical_params([" b = 2", "a=1", ""]) == "a=1;b=2"
    with pytest.raises(ValueError, match="localizer_params must be KEY=VALUE"):
        TrialSpec("paper", "SC", "gr", "pid", 0, 0.0, 0.0, 0, 1, localizer_params="b=2;a=1")


def test_a_plugin_label_gives_a_trial_id_that_is_a_file_name_everywhere():
    spec = TrialSpec("paper", "SC", "mypkg.loc:Mine", "pid", 0, 0.05, math.radians(10), 1, 7)
    assert spec.trial_id == "paper-SC-mypkg.loc..Mine-pid-s0-r1"
    assert TrialSpec("paper", "SC", "gr", "pid", 0, 0.05, 0.17, 1, 7).trial_id == "paper-SC-gr-pid-s0-r1"


def test_the_learned_studys_algorithm_is_checked_when_its_trials_are_built():
    options = studies.options_for(studies.get("learned"), algo="dqn")
    with pytest.raises(ValueError, match="unknown --algo 'dqn'; valid: ppo, sac"):
        studies.get("learned").trials(options)
