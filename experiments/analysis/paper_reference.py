"""The paper's published numbers, as data (Chinchilla et al., RA-L 2025, sections V-A, V-B, VI).

Everything the reproduction is compared against lives here, so the statistics, figures and report
never hard-code a paper value. Rates and reductions are fractions in [0, 1]; lengths in mm, angles
in degrees, times in ms.

Reading of the trial count
--------------------------
Section V-A: "Each combination of initial position and angle was tested three times across all
four scenarios, resulting in a total of 72 docking attempts." Three start poses x three repetitions
x four scenarios is 36, so the 72 attempts only add up if both algorithms were run: 36 trials per
algorithm, 9 per (scenario, algorithm) cell, 72 in all. The CL success rate in SC supports this
reading: 56 % is 5/9 (55.6 %), a value 9 trials per cell can produce. ``cartdock paper`` therefore
runs 4 x 3 x 3 = 36 trials per localizer, 72 for GR and CL together.

Other readings recorded here
----------------------------
- The paper calls the one-wall scenario "WC" in V-A and "NW" in V-B; Fig. 9 and the rest of the
  text call it SW. It is SW here.
- V-B calls algorithm and scenario "within-subject factors", but every trial is an independent
  docking run, each trial seeing one algorithm in one scenario; the analysis here is the usual
  completely randomised two-factor (between-subjects) ANOVA.
- The abstract's "86 % increase in success rate" is the difference of the mean success rates over
  the four scenarios: GR 100 % minus CL (56 + 0 + 0 + 0) / 4 = 14 %, i.e. 86 percentage points.
- The overall error reduction of 70.0 % is the mean of the three per-type reductions
  (74.6 + 73.5 + 62.0) / 3 = 70.03 %.
- "Docking accuracy within +-5.06 mm and +-1.11 deg" is read as a bound: the largest absolute
  position error (x or y) and the largest absolute yaw error over the GR trials.
- The 155 ms / 30 ms timings are for detecting the station AND computing a velocity command on the
  robot's computer; the simulator's ``loc_ms_median`` times the localizer only, on another machine,
  so the comparison is indicative only.
- V-B reports the simple main effect of the algorithm on y_err as significant in SC, SW and DC,
  while VI-C reports the pairwise GR-vs-CL difference in y_err as significant in all four
  scenarios. With two algorithms the two tests coincide when they share the error term, so the
  paper is not self-consistent here; both statements are recorded as published.
"""

from __future__ import annotations

from typing import Any

#: Scenario order used by the paper's figures.
SCENARIOS: tuple[str, ...] = ("SC", "SW", "DC", "TW")
#: The paper's algorithm names; our localizer names are their lower-case forms ("gr", "cl").
ALGORITHMS: tuple[str, ...] = ("GR", "CL")
#: Error columns in the paper's order (y_err, x_err, yaw_err) and their display names.
ERROR_COLUMNS: tuple[str, ...] = ("y_err_mm", "x_err_mm", "yaw_err_deg")
ERROR_LABELS: dict[str, str] = {"y_err_mm": "y_err [mm]", "x_err_mm": "x_err [mm]", "yaw_err_deg": "yaw_err [deg]"}

TRIALS_TOTAL = 72
TRIALS_PER_ALGORITHM = 36
TRIALS_PER_CELL = 9
START_OFFSETS_MM_DEG: tuple[tuple[float, float], ...] = ((50.0, 10.0), (-50.0, -10.0), (0.0, 0.0))
REPETITIONS = 3

#: Success criterion (V-A): |x_err|, |y_err| <= 35 mm and |yaw_err| <= 4 deg.
TOLERANCE = {"position_mm": 35.0, "yaw_deg": 4.0}

#: Fig. 10(c) and V-B: docking success rate per algorithm and scenario.
SUCCESS_RATE: dict[str, dict[str, float]] = {
    "GR": {"SC": 1.0, "SW": 1.0, "DC": 1.0, "TW": 1.0},
    "CL": {"SC": 0.56, "SW": 0.0, "DC": 0.0, "TW": 0.0},
}

#: V-B / Fig. 11(d): error reduction of GR relative to CL ("on average" over the scenarios).
ERROR_REDUCTION: dict[str, float] = {"y_err_mm": 0.746, "x_err_mm": 0.735, "yaw_err_deg": 0.620, "overall": 0.700}

#: Abstract and conclusion: GR docking accuracy bound.
ACCURACY_GR = {"position_mm": 5.06, "yaw_deg": 1.11}

#: V-B: time to detect the station and compute a velocity command (ms).
TIMING_MS: dict[str, float] = {"GR": 155.0, "CL": 30.0}
CONTROL_PERIOD_MS = 200.0  # target control loop of 5 Hz

#: V-B: two-way interaction scenario x algorithm, significant for all three error types.
INTERACTION_P_BELOW: dict[str, float] = {"y_err_mm": 1e-3, "x_err_mm": 1e-3, "yaw_err_deg": 1e-3}

#: V-B: simple main effect of the algorithm within each scenario: where it was significant, and at
#: what level. Scenarios not listed were not reported significant.
SIMPLE_EFFECT_ALGORITHM: dict[str, dict[str, Any]] = {
    "y_err_mm": {"significant_in": ("SC", "SW", "DC"), "p_below": 1e-2},
    "x_err_mm": {"significant_in": ("SW", "DC", "TW"), "p_below": 1e-4},
    "yaw_err_deg": {"significant_in": ("SW", "DC"), "p_below": 1e-3},
}

#: V-B: simple main effect of the scenario within each algorithm: significant (p < 0.01) for all
#: three error types ("between GR and CL ... across scenarios"; read as: within both algorithms).
SIMPLE_EFFECT_SCENARIO: dict[str, dict[str, Any]] = {
    err: {"significant_in": ALGORITHMS, "p_below": 1e-2} for err in ERROR_COLUMNS
}

#: VI-C: pairwise GR vs CL within each scenario (Shaffer's correction): significant in
PAIRWISE_ALGORITHM: dict[str, tuple[str, ...]] = {
    "y_err_mm": ("SC", "SW", "DC", "TW"),
    "x_err_mm": ("SW", "DC", "TW"),
    "yaw_err_deg": ("SW", "DC"),
}

#: Section V-B and VI, as published (paraphrased where marked by the brackets).
FINDINGS: tuple[str, ...] = (
    "Assumptions: normality (Shapiro-Wilk, p > 0.05) and homogeneity of variance (Levene, p > 0.05) "
    "were confirmed before the analysis.",
    "Two-way ANOVA (algorithm x scenario) on y_err, x_err and yaw_err: significant two-way interaction "
    "(p < 0.001) for all three error types.",
    "Simple main effect of the algorithm: significant (p < 0.01) in y_err for SC, SW and DC; (p < 0.0001) "
    "in x_err for SW, DC and TW; (p < 0.001) in yaw_err for SW and DC.",
    "Simple main effect of the scenario: significant differences (p < 0.01) for y_err, x_err and yaw_err.",
    "Pairwise comparisons, Shaffer's modified sequentially rejective Bonferroni correction: significant "
    "differences between the algorithms and between the scenarios within each algorithm; GR vs CL "
    "significant in y_err for all scenarios, in yaw_err for SW and DC, in x_err for SW, DC and TW (VI-C).",
    "Within GR: yaw_err stable across scenarios; significant differences in y_err across scenarios (VI-B).",
    "Error reduction GR vs CL: y_err 74.6 %, x_err 73.5 %, yaw_err 62.0 %, overall 70.0 %.",
    "Timing: 155.0 ms (GR) and 30.0 ms (CL) per detection and velocity command, within the 200 ms (5 Hz) loop.",
)


def as_dict() -> dict[str, Any]:
    """All published values as one JSON-serialisable dict (for summary.json and the report)."""
    return {
        "source": "Chinchilla et al., RA-L 2025 (ICRA 2026), sections V-A, V-B, VI; Fig. 10, 11",
        "trials": {"total": TRIALS_TOTAL, "per_algorithm": TRIALS_PER_ALGORITHM, "per_cell": TRIALS_PER_CELL,
                   "start_offsets_mm_deg": [list(s) for s in START_OFFSETS_MM_DEG], "repetitions": REPETITIONS},
        "tolerance": dict(TOLERANCE),
        "success_rate": {a: dict(v) for a, v in SUCCESS_RATE.items()},
        "error_reduction": dict(ERROR_REDUCTION),
        "accuracy_gr": dict(ACCURACY_GR),
        "timing_ms": dict(TIMING_MS),
        "interaction_p_below": dict(INTERACTION_P_BELOW),
        "simple_effect_algorithm": {e: {"significant_in": list(v["significant_in"]), "p_below": v["p_below"]}
                                    for e, v in SIMPLE_EFFECT_ALGORITHM.items()},
        "simple_effect_scenario": {e: {"significant_in": list(v["significant_in"]), "p_below": v["p_below"]}
                                   for e, v in SIMPLE_EFFECT_SCENARIO.items()},
        "pairwise_algorithm_significant_in": {e: list(v) for e, v in PAIRWISE_ALGORITHM.items()},
        "findings": list(FINDINGS),
    }


def paper_name(label: str) -> str | None:
    """Map one of our method labels to the paper's algorithm name ("gr" -> "GR"), or None."""
    up = str(label).upper()
    return up if up in ALGORITHMS else None


__all__ = ["ACCURACY_GR", "ALGORITHMS", "CONTROL_PERIOD_MS", "ERROR_COLUMNS", "ERROR_LABELS", "ERROR_REDUCTION",
           "FINDINGS", "INTERACTION_P_BELOW", "PAIRWISE_ALGORITHM", "REPETITIONS", "SCENARIOS",
           "SIMPLE_EFFECT_ALGORITHM", "SIMPLE_EFFECT_SCENARIO", "START_OFFSETS_MM_DEG", "SUCCESS_RATE", "TIMING_MS",
           "TOLERANCE", "TRIALS_PER_ALGORITHM", "TRIALS_PER_CELL", "TRIALS_TOTAL", "as_dict", "paper_name"]
