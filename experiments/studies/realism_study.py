"""``cartdock realism``: each sensing and timing effect alone and all together
(`experiments.studies.realism`: the trials, the table and the figures) as a study: its options,
configuration, the files it writes and its report section."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from experiments.runner.outputs import Output
from experiments.studies.base import PART_OUTPUTS, add_repetitions

if TYPE_CHECKING:  # the heavy modules are imported where used: `cartdock realism --help` reads none of them
    import pandas as pd

    from experiments.runner.spec import TrialSpec

REALISM_CSV = "realism.csv"


class RealismStudy:
    name = "realism"
    summary = ("each sensing and timing effect alone and all together, for GR, the paper's GR and CL with raw, EKF, "
               "UKF and scale-UKF beliefs and the graceful law, with and without de-skew")
    outputs = (*PART_OUTPUTS,
               Output(REALISM_CSV, "success and stop errors per profile, localizer, controller, de-skew"))

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_repetitions(parser)

    def trials(self, options: argparse.Namespace) -> list[TrialSpec]:
        from experiments.studies.realism import realism_trials

        return realism_trials(options.reps, options.seed, options.quick)

    def config(self, options: argparse.Namespace) -> dict:
        from dock_env.realism import PROFILES, realism_kwargs
        from experiments.studies.realism import DESKEW_PROFILES

        return {"reps": options.reps, "base_seed": options.seed, "quick": options.quick,
                "profiles": {p: realism_kwargs(p) for p in PROFILES}, "deskew_profiles": DESKEW_PROFILES}

    def analyse(self, trials: pd.DataFrame, out: Path, options: argparse.Namespace, timing: dict) -> dict:
        import pandas as pd

        from experiments.runner.files import write_atomic
        from experiments.runner.outputs import TRIALS_CSV
        from experiments.studies.parts import summarize_parts
        from experiments.studies.realism import plot_realism, realism_table, split_variants

        summarize_parts(trials, out, method="gr", baseline="cl", timing=timing, split=split_variants, figures=False)
        table = realism_table(pd.read_csv(out / TRIALS_CSV))
        write_atomic(out / REALISM_CSV, table.to_csv(index=False, float_format="%.6g"))
        plot_realism(table, out / "figures")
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
        condition_figures(doc, out / "figures", {}, "")
        doc.table(["profile", "de-skew", "localizer", "controller", "docked / trials", "max |x| mm", "max |y| mm",
                   "max |yaw| deg"],
                  [[r.profile, "yes" if r.deskew else "no", stats.display_name(r.localizer), r.controller,
                    f"{r.docked}/{r.n}", *(stats.format_number(None if pd.isna(v) else v, d) for v, d in
                                           ((r.max_abs_x_mm, 1), (r.max_abs_y_mm, 2), (r.max_abs_yaw_deg, 2)))]
                   for r in table.itertuples()])
        protocol_sections(doc, out, figures=False)
