"""``cartdock realism``: each sensing and timing effect alone and all together
(`experiments.studies.realism`: the trials, the table and the figures) as a study: its options,
configuration, the files it writes and its report section."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.runner.outputs import Output
from experiments.studies.base import PART_OUTPUTS, add_repetitions, comma_names

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock realism --help` reads none of them
    import pandas as pd

    from experiments.runner.spec import TrialSpec

REALISM_CSV = "realism.csv"
ESTIMATORS_CSV = "estimators.csv"
ESTIMATORS_FIGURE = "figures/estimators.png"
CONSISTENCY_CSV = "consistency.csv"
CONSISTENCY_FIGURE = "figures/consistency.png"


class RealismStudy:
    name = "realism"
    summary = ("each sensing and timing effect alone and all together, for GR, the paper's GR and CL with raw, EKF, "
               "UKF, scale-UKF and far-end beliefs, a faster PID and the graceful law, with and without de-skew")
    outputs = (*PART_OUTPUTS,
               Output(REALISM_CSV, "success and stop errors per profile, localizer, controller, de-skew"),
               Output(ESTIMATORS_CSV, "what each estimator buys over raw GR, per profile variant, prior-free and "
                                      "with the prior"),
               Output(ESTIMATORS_FIGURE, "the estimator comparison in one figure"),
               Output(CONSISTENCY_CSV, "GR's per-scan NEES per profile variant, prior arm and evidence, against "
                                       "its 95 % band"),
               Output(CONSISTENCY_FIGURE, "GR's covariance consistency per realism effect in one figure"))

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_repetitions(parser)
        parser.add_argument("--profiles", type=comma_names, metavar="A,B", default=None,
                            help="comma-separated realism profiles (default: every one of dock_env.realism)")
        parser.add_argument("--localizers", type=comma_names, metavar="A,B", default=None,
                            help="comma-separated localizers (default: gr,gr_faithful,cl; gr also with the prior)")
        parser.add_argument("--controllers", type=comma_names, metavar="A,B", default=None,
                            help="comma-separated controller labels (default: pid,pid+ekf,pid+ukf,pid+ukf_scale,"
                                 "pid+ekf_far_end,pid_fast,pid_fast+ekf_far_end,graceful)")

    def trials(self, options: argparse.Namespace) -> list[TrialSpec]:
        from experiments.studies.realism import realism_trials

        return realism_trials(options.reps, options.seed, options.quick, **self._selection(options))

    @staticmethod
    def _selection(options: argparse.Namespace) -> dict:
        from dock_env.realism import PROFILES
        from experiments.studies.realism import REALISM_CONTROLLERS, REALISM_LOCALIZERS

        return {"profiles": list(options.profiles or PROFILES),
                "localizers": list(options.localizers or REALISM_LOCALIZERS),
                "controllers": list(options.controllers or REALISM_CONTROLLERS)}

    def config(self, options: argparse.Namespace) -> dict:
        from dock_env.realism import realism_kwargs
        from experiments.studies.realism import DESKEW_PROFILES, PRIOR_LOCALIZERS

        chosen = self._selection(options)
        return {"reps": options.reps, "base_seed": options.seed, "quick": options.quick, **chosen,
                "profile_settings": {p: realism_kwargs(p) for p in chosen["profiles"]},
                "deskew_profiles": DESKEW_PROFILES, "prior_localizers": PRIOR_LOCALIZERS}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        import pandas as pd

        from experiments.runner.files import write_atomic
        from experiments.runner.outputs import TRIALS_CSV
        from experiments.studies.consistency import consistency_table, plot_consistency
        from experiments.studies.estimators import estimator_table, plot_estimators
        from experiments.studies.parts import summarize_parts
        from experiments.studies.realism import plot_realism, realism_table, split_variants

        saved = pd.read_csv(out / TRIALS_CSV)
        if {"gr", "cl"} <= set(saved["localizer"]):
            summarize_parts(trials, out, method="gr", baseline="cl", timing=timing, split=split_variants,
                            figures=False)
        table = realism_table(saved)
        write_atomic(out / REALISM_CSV, table.to_csv(index=False, float_format="%.6g"))
        plot_realism(table, out / "figures")
        if "gr" in set(saved["localizer"]):
            estimators = estimator_table(saved)
            write_atomic(out / ESTIMATORS_CSV, estimators.to_csv(index=False, float_format="%.6g"))
            plot_estimators(estimators, out / ESTIMATORS_FIGURE)
            consistency = consistency_table(saved)
            write_atomic(out / CONSISTENCY_CSV, consistency.to_csv(index=False, float_format="%.6g"))
            plot_consistency(consistency, out / CONSISTENCY_FIGURE)
        return {"table": table.to_dict("records")}

    def headline(self, summary: dict) -> str:
        import pandas as pd

        from experiments.studies.realism import TABLE_COLUMNS, format_realism_table

        return format_realism_table(pd.DataFrame(summary["table"], columns=TABLE_COLUMNS))

    def report(self, doc, out: Path) -> None:
        """The section of the study's table (``realism.csv``) and figures, then each profile's statistics."""
        import pandas as pd

        from experiments.analysis import stats
        from experiments.reporting.report import condition_figures, protocol_sections

        table = pd.read_csv(out / REALISM_CSV)
        doc.h(2, "Realism profiles")
        doc.p("Each sensing and timing effect of dock_env.realism alone, and all together (paper), on the paper "
              "protocol: success, and the largest |x|, |y|, |yaw| at the stop over the docked trials (-: none "
              "docked). The statistics of each profile follow in their own sections.")
        condition_figures(doc, out / "figures", {}, "", captions={Path(ESTIMATORS_FIGURE).name: (
            "Each estimator against raw GR per profile variant, prior-free (top) and with the prior (bottom): "
            "success with its Wilson 95 % interval, and |x|, |y|, |yaw| at the stop (marker: median; line: up to "
            "the largest; dashed: the tolerance)."), Path(CONSISTENCY_FIGURE).name: (
            "GR's mean NEES per profile variant for the estimates fixed by the legs and by the far ends, prior-free "
            "(top) and with the prior (bottom); the bar is the 95 % band an honest covariance's mean falls in, "
            "the dashed line 3.")})
        doc.table(["profile", "de-skew", "localizer", "controller", "docked / trials", "max |x| mm", "max |y| mm",
                   "max |yaw| deg"],
                  [[r.profile, "yes" if r.deskew else "no", stats.display_name(r.localizer), r.controller,
                    f"{r.docked}/{r.n}", *(stats.format_number(None if pd.isna(v) else v, d) for v, d in
                                           ((r.max_abs_x_mm, 1), (r.max_abs_y_mm, 2), (r.max_abs_yaw_deg, 2)))]
                   for r in table.itertuples()])
        if (out / ESTIMATORS_CSV).exists():
            self._estimator_section(doc, out)
        if (out / CONSISTENCY_CSV).exists():
            self._consistency_section(doc, out)
        protocol_sections(doc, out, figures=False)

    @staticmethod
    def _estimator_section(doc, out: Path) -> None:
        """What each estimator buys over raw GR (`experiments.studies.estimators`)."""
        import pandas as pd

        from experiments.analysis import stats

        table = pd.read_csv(out / ESTIMATORS_CSV)
        doc.h(2, "What the estimators buy over raw GR")
        doc.p("GR's trials of every profile variant, prior-free and with the navigation prior, each estimator on the "
              "same seeds as raw GR (pid): success with its Wilson 95 % interval, the median and the largest |x|, "
              "|y|, |yaw| at the stop over the docked trials, and the trials raw GR docked that the estimator did "
              "not.")

        def cell(median, largest, digits):
            if pd.isna(largest):
                return "-"
            return f"{stats.format_number(median, digits)} / {stats.format_number(largest, digits)}"

        doc.table(["variant", "prior", "controller", "docked / trials (95 % CI)", "|x| mm median / max",
                   "|y| mm median / max", "|yaw| deg median / max", "lost vs raw"],
                  [[r.variant, "yes" if r.prior else "no", r.controller,
                    f"{r.docked}/{r.n} ({r.success_low_pct:.0f}-{r.success_high_pct:.0f} %)",
                    cell(r.median_abs_x_mm, r.max_abs_x_mm, 1), cell(r.median_abs_y_mm, r.max_abs_y_mm, 1),
                    cell(r.median_abs_yaw_deg, r.max_abs_yaw_deg, 2), r.lost_vs_raw]
                   for r in table.itertuples()])

    @staticmethod
    def _consistency_section(doc, out: Path) -> None:
        """GR's covariance against its errors (`experiments.studies.consistency`)."""
        import pandas as pd

        table = pd.read_csv(out / CONSISTENCY_CSV)
        doc.h(2, "Whether GR's covariances tell the truth")
        doc.p("Per profile variant, prior arm and evidence (legs: the legs' front faces fixed the along-rail "
              "position; far ends: the rails' far ends did): GR's estimates, their mean NEES against the truth at "
              "their scan (3 when the covariance is honest), the median lag-1 autocorrelation of their along-rail "
              "error, and the 95 % band of the mean for that many estimates so correlated.")
        doc.table(["variant", "prior", "evidence", "estimates", "mean NEES", "lag-1 r", "95 % band", "verdict"],
                  [[r.variant, "yes" if r.prior else "no", r.evidence.replace("_", " "), r.scans,
                    f"{r.nees_mean:.2f}", f"{r.r1:.2f}", f"{r.band_low:.2f}-{r.band_high:.2f}", r.verdict]
                   for r in table.itertuples()])
