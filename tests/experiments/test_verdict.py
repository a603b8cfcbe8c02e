"""The verdict on the paper's claims: its lines for trials tables whose outcome is known by
construction, its place at the top of the report, and its print at the end of ``cartdock paper``."""

import math
from html import escape as escape_html

import pandas as pd
import pytest

from experiments.analysis import stats
from experiments.analysis.claims import claims, verdicts
from experiments.reporting import report
from experiments.runner.trial import TRIAL_COLUMNS
from experiments.studies import paper as paper_study

SCENARIOS = ("SC", "SW", "DC", "TW")
#: How each undocked CL trial ends, per scenario: (collided, final_phase).
CL_ENDING = {"SC": (True, "failed"), "SW": (True, "failed"), "DC": (False, "failed"), "TW": (False, "approach")}


def _wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def _row(scenario: str, localizer: str, rep: int, success: bool, x: float, y: float, yaw: float,
         collided: bool = False, phase: str = "docked", condition: str = "paper") -> dict:
    row = dict.fromkeys(TRIAL_COLUMNS, 0.0)
    row.update(trial_id=f"{condition}-{scenario}-{localizer}-pid-s0-r{rep}", condition=condition, scenario=scenario,
               localizer=localizer, controller="pid", rep=rep, seed=rep, success=success, collided=collided,
               final_phase=phase, x_err_mm=x, y_err_mm=y, yaw_err_deg=yaw, profile="ideal", deskew=False,
               variant="", prior=False, start_distance_m=1.36)
    return row


def paper_table(cl_docked: dict[str, int] | None = None, gr_failed: dict[str, int] | None = None,
                cl_yaw: float = 5.0, gr_x: dict[tuple[str, int], float] | None = None,
                condition: str = "paper") -> pd.DataFrame:
    """9 trials per (scenario, method). GR docks with |x| 3, |y| 1 mm, |yaw| 0.5 deg (except ``gr_x``
    at (scenario, rep)) but for ``gr_failed`` trials per scenario, which collide; CL docks
    ``cl_docked`` per scenario (default: the paper's 5 in SC, none elsewhere), the rest ending as
    in `CL_ENDING`, always with |x| 30, |y| 10 mm and |yaw| ``cl_yaw``: a 90 % error reduction."""
    cl_docked = {"SC": 5, **(cl_docked or {})}
    gr_failed, gr_x = gr_failed or {}, gr_x or {}
    rows = []
    for s in SCENARIOS:
        for rep in range(9):
            sign = (-1) ** rep
            failed = rep < gr_failed.get(s, 0)
            rows.append(_row(s, "gr", rep, not failed, sign * gr_x.get((s, rep), 3.0), sign * 1.0, sign * 0.5,
                             collided=failed, phase="failed" if failed else "docked", condition=condition))
            docked = rep < cl_docked.get(s, 0)
            collided, phase = (False, "docked") if docked else CL_ENDING[s]
            rows.append(_row(s, "cl", rep, docked, sign * 30.0, 10.0, sign * cl_yaw, collided=collided, phase=phase,
                             condition=condition))
    return pd.DataFrame(rows, columns=TRIAL_COLUMNS)


def lines(trials: pd.DataFrame) -> dict[str, str]:
    return {v.claim: v.line() for v in verdicts(trials)}


def test_the_papers_numbers_hold_every_claim_with_our_counts_and_intervals():
    got = lines(paper_table())
    assert all(text.endswith("; holds.") for text in got.values()), got
    low, high = _wilson(36, 36)
    assert f"ours 36/36 = 100 %, Wilson 95 % {100 * low:.0f}-{100 * high:.0f} % (SC 9/9, SW 9/9, DC 9/9, TW 9/9)" \
        in got["gr_docks"]
    assert "ours +-3.00 mm, +-0.50 deg (largest |error| over 36 trials); paper +-5.06 mm, +-1.11 deg" in got["gr_bound"]
    low, high = _wilson(5, 9)
    assert f"ours 5/9 = 56 %, Wilson 95 % {100 * low:.0f}-{100 * high:.0f} %; paper 56 % (5/9)" in got["cl_sc"]
    low, high = _wilson(0, 27)
    assert f"ours 0/27 = 0 %, Wilson 95 % 0-{100 * high:.0f} % (SW 0/9, DC 0/9, TW 0/9)" in got["cl_others"]
    assert ("ours overall 90.0 % (y 90.0 %, x 90.0 %, yaw 90.0 %; mean over scenarios, 36 GR and 36 CL trials); "
            "paper overall 70.0 % (y 74.6 %, x 73.5 %, yaw 62.0 %)") in got["error_reduction"]


def test_a_gr_error_beyond_the_bound_shows_ours_and_where():
    text = lines(paper_table(gr_x={("DC", 4): 6.2}))["gr_bound"]
    assert "ours +-6.20 mm, +-0.50 deg" in text and "paper +-5.06 mm, +-1.11 deg" in text
    assert text.endswith("does not hold: |x| 6.20 mm in DC > 5.06 mm.")


def test_gr_failures_name_their_scenario_and_ending():
    got = lines(paper_table(gr_failed={"SW": 2}))
    assert "ours 34/36 = 94 %" in got["gr_docks"] and "SW 7/9" in got["gr_docks"]
    assert got["gr_docks"].endswith("does not hold: SW 2/9 undocked (2 collided).")
    assert got["gr_bound"].endswith("does not hold: 2 of 36 trials undocked.")


@pytest.mark.parametrize(("k", "side", "ending"), [(9, "above", ""), (1, "below", "; the undocked: 8 collided")])
def test_cl_sc_outside_the_interval(k, side, ending):
    text = lines(paper_table(cl_docked={"SC": k}))["cl_sc"]
    low, high = _wilson(k, 9)
    assert f"ours {k}/9 = {100 * k / 9:.0f} %, Wilson 95 % {100 * low:.0f}-{100 * high:.0f} %; paper 56 % (5/9)" in text
    assert text.endswith(f"does not hold: our interval lies {side} 56 %{ending}.")


def test_cl_docking_beside_walls_breaks_the_zero_claim():
    text = lines(paper_table(cl_docked={"SW": 3, "TW": 1}))["cl_others"]
    assert "ours 4/27 = 15 %" in text and "(SW 3/9, DC 0/9, TW 1/9)" in text
    assert text.endswith("does not hold: CL docks in SW 3/9, TW 1/9.")


def test_error_reduction_below_the_papers_names_the_error_type():
    got = lines(paper_table(cl_yaw=0.5))  # CL's |yaw| is GR's: no reduction
    assert "ours overall 60.0 % (y 90.0 %, x 90.0 %, yaw 0.0 %;" in got["error_reduction"]
    assert got["error_reduction"].endswith(
        "does not hold: yaw 0.0 % < 62.0 %, least in SC (0.0 %: mean |yaw| GR 0.50 deg, CL 0.50 deg).")
    assert claims(paper_table(cl_yaw=0.5))["all"] is True  # the outcome claims still hold


def test_claims_without_trials_are_not_checked():
    got = lines(paper_table().query("scenario != 'TW'"))
    assert got["cl_others"].endswith("; not checked: no CL trials in TW.")
    assert got["gr_docks"].endswith("; holds.")


def _folder(tmp_path, trials: pd.DataFrame):
    d = tmp_path / "study"
    d.mkdir()
    trials.to_csv(d / "trials.csv", index=False)
    return d


def test_the_report_opens_with_the_verdict_in_html_and_markdown(tmp_path):
    d = _folder(tmp_path, paper_table(gr_x={("SW", 0): 7.5}))
    html, md = report.build_report(d)
    for text, escape in ((html, escape_html), (md, str)):
        first = text.index(escape("Verdict: the paper's claims on our trials"))
        assert first < text.index("Reproduction of the docking study") < text.index("Results")
    assert "<li>GR within +-5.06 mm, +-1.11 deg: ours +-7.50 mm, +-0.50 deg" in html
    assert "- GR within +-5.06 mm, +-1.11 deg: ours +-7.50 mm, +-0.50 deg" in md
    assert "does not hold: |x| 7.50 mm in SW &gt; 5.06 mm.</li>" in html
    assert "- GR docks in every trial: ours 36/36" in md and md.count("; holds.") == 4


def test_only_the_papers_protocol_enters_the_verdict(tmp_path):
    mixed = pd.concat([paper_table(), paper_table(cl_docked={"SC": 9}, condition="hard")])
    assert report.paper_protocol(mixed)["condition"].unique().tolist() == ["paper"]
    _, md = report.build_report(_folder(tmp_path, mixed))
    assert "ours 5/9 = 56 %" in md and md.count("Verdict: the paper's claims") == 1
    other = tmp_path / "other"
    other.mkdir()
    paper_table(condition="sweep").to_csv(other / "trials.csv", index=False)
    assert "Verdict" not in report.build_report(other)[1]


def test_cartdock_paper_prints_the_verdict_after_its_table(monkeypatch, tmp_path):
    trials = paper_table(cl_docked={"SC": 9})
    monkeypatch.setattr("experiments.studies.parts.summarize_parts",
                        lambda rows, *a, **k: {"paper": stats.summarize(rows)})
    monkeypatch.setattr("experiments.reporting.snapshots.plot_recognition", lambda *a, **k: None)
    study = paper_study.PaperStudy()
    summary = study.analyse(trials, tmp_path, type("Options", (), {"seed": 0})(), {})
    text = study.headline(summary)
    table, _, verdict = text.partition("The paper's claims on our trials\n")
    assert "Success rate" in table and verdict.count("\n") == 5
    assert "  CL 56 % in SC (inside our Wilson 95 % interval): ours 9/9 = 100 %" in verdict
    assert "does not hold: our interval lies above 56 %." in verdict
