"""The ``cartdock`` command line: one subcommand per registered study (`experiments.studies`) or
tool (`TOOLS`); ``cartdock --help`` lists them, ``cartdock CMD --help`` gives one's options.

Only the chosen command's module is imported, so ``--help`` and argument errors cost no more than
reading this table. Errors in the input (a ValueError, or a missing, misplaced or clashing file or
folder) print one line ``cartdock: error: ...`` and exit with 2 (``--traceback`` shows the
traceback instead). Ctrl-C at any moment prints one line and exits with 130: during a study,
``N/M trials saved in DIR; re-run the same command to resume``.
"""

from __future__ import annotations

import argparse
import sys
from importlib import import_module

from experiments import studies

#: The commands that are not studies: name -> (summary, MODULE:CLASS of an object with
#: ``add_arguments(parser)`` and ``run(args) -> exit status``).
TOOLS = {
    "train": ("train a stable-baselines3 docking policy (PPO or SAC)", "experiments.tools.commands:Train"),
    "imitate": ("a scan policy by imitation of GR + PID: Minari demonstrations, behaviour cloning, DAgger",
                "experiments.imitation.command:Imitate"),
    "report": ("one self-contained HTML report of a results folder", "experiments.tools.commands:Report"),
    "bench": ("env steps/s and localizer ms per scan, beside references", "experiments.tools.commands:Bench"),
    "docs": ("rewrite the measured tables of docs/ and the README from results folders",
             "experiments.tools.commands:Docs"),
    "demo": ("one docking episode written as PNG + GIF", "experiments.tools.commands:Demo"),
    "record": ("record simulated episodes as a ROS 2 bag (MCAP)", "experiments.tools.commands:Record"),
    "replay": ("localize the laser scans of any ROS 1/2 bag offline", "experiments.tools.commands:Replay"),
    "ros": ("live ROS 2 nodes over DDS: detect (GR as a dock detector), sim (the env), pid (a controller)",
            "experiments.ros.command:Ros"),
}

DESCRIPTION = """\
CartDock: a factory robot docks under a passive cart from 2D lidar scans (a pymunk
simulation of Chinchilla et al., RA-L 2025). Runs the paper's study (GR vs CL localization)
and the studies beyond it, trains learned policies, benchmarks, reports and ROS bags."""
EPILOG = """\
Every study resumes: re-running the same command skips the trials saved in --out (Ctrl-C keeps
them); more localizers, controllers or repetitions extend a finished study; a folder made with
other settings is refused unless --force starts it over. `cartdock STUDY --help` lists the files
a study writes.

examples:
  cartdock paper                                # the paper's study on its defaults (as `make run`)
  cartdock paper --out results/quick --quick    # 16 trials, a minute
  cartdock report results/paper
  cartdock paper --help

exit status: 0 done, 1 the demo did not dock, 2 bad input, 130 interrupted"""


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the epilog's layout; appends "(default: X)" to every option with a meaningful default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text, default = action.help or "", action.default
        hidden = default is None or default is False or default == [] or default == argparse.SUPPRESS
        if hidden or not action.option_strings or "%(default)" in text or "(default:" in text:
            return text
        if isinstance(default, tuple):
            default = ",".join(map(str, default))
        return f"{text} (default: {str(default).replace('%', '%%')})"


def add_shared_options(parser: argparse.ArgumentParser, study_name: str) -> None:
    """The options every study takes (`experiments.studies.base.SHARED_OPTIONS`), defined once."""
    from experiments.runner.backends import BACKENDS
    from experiments.studies.base import positive_int

    group = parser.add_argument_group("options of every study")
    group.add_argument("--out", default=f"results/{study_name}", metavar="DIR",
                       help="results folder: created if missing; a re-run resumes the trials saved there")
    group.add_argument("--jobs", type=positive_int, default=2, help="parallel workers (local processes or Ray CPUs)")
    group.add_argument("--seed", type=int, default=None,
                       help="base seed of the per-trial SeedSequence (default: 0; a sweep: its grid's base_seed)")
    group.add_argument("--backend", default="local", choices=BACKENDS,
                       help="where trials run: local worker processes, or Ray tasks (pip install -e '.[ray]'); "
                            "the rows are the same")
    group.add_argument("--address", default=None, metavar="ADDR",
                       help="with --backend ray: an existing Ray cluster (HOST:6379, as `ray start --head` prints); "
                            "without it a local Ray instance of --jobs CPUs is started")
    group.add_argument("--force", action="store_true",
                       help="delete the results already in DIR and run every trial again (needed when DIR holds a "
                            "study made with other settings)")
    group.add_argument("--no-progress", dest="progress", action="store_false",
                       help="no progress bar while trials run, nor the line on compiling the kernels (stderr)")


def _outputs_epilog(study) -> str:
    from experiments.runner.outputs import TRIAL_OUTPUTS

    lines = [f"  {o.pattern:24s} {o.what}" for o in (*TRIAL_OUTPUTS, *study.outputs)]
    return "writes into DIR (--out):\n" + "\n".join(lines)


def _fill_study(parser: argparse.ArgumentParser, name: str) -> None:
    study = studies.get(name)
    parser.epilog = _outputs_epilog(study)
    study.add_arguments(parser)
    add_shared_options(parser, name)
    parser.set_defaults(func=lambda args: _run_study(study, args))


def _fill_tool(parser: argparse.ArgumentParser, name: str) -> None:
    module, _, attribute = TOOLS[name][1].partition(":")
    tool = getattr(import_module(module), attribute)()
    tool.add_arguments(parser)
    parser.set_defaults(func=tool.run)


def _chosen(argv: list[str]) -> str | None:
    """The command named in ``argv`` (its first word that is not an option)."""
    return next((word for word in argv if not word.startswith("-")), None)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s subparser gets its options (the others are listed with their summary)."""
    parser = argparse.ArgumentParser(prog="cartdock", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=_HelpFormatter)
    parser.add_argument("--traceback", action="store_true",
                        help="on an error, show the full traceback instead of one line")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                title="commands (cartdock COMMAND --help for its options)")
    entries = {**studies.catalog(), **{name: summary for name, (summary, _) in TOOLS.items()}}
    for name, summary in entries.items():
        child = sub.add_parser(name, help=summary, formatter_class=_HelpFormatter,
                               description=summary[:1].upper() + summary[1:] + ".")
        if name == command:
            (_fill_tool if name in TOOLS else _fill_study)(child, name)
    return parser


def _run_study(study, args: argparse.Namespace) -> int:
    summary = studies.run(study, args)
    print(study.headline(summary))
    print("\n" + closing(study, args, summary))
    return 0


def closing(study, args: argparse.Namespace, summary: dict) -> str:
    """What the run did and wrote, from ``summary``'s timing."""
    from experiments.runner.outputs import TRIAL_OUTPUTS
    from experiments.runner.store import written_outputs

    n, k = summary["study_trials"], summary["trials_run_this_run"]
    total = (f"; {summary['wall_time_s']:.1f} s over the {summary['runs']} runs of this study"
             if summary["runs"] > 1 else "")
    where = f"{args.jobs} jobs" + ("" if args.backend == "local" else f", {args.backend} backend")
    return (f"ran {k} of {n} trials in {summary['wall_time_this_run_s']:.1f} s ({n - k} already saved; "
            f"{where}){total}\nwrote {args.out}/: "
            f"{', '.join(written_outputs(args.out, (*TRIAL_OUTPUTS, *study.outputs)))}")


# What the commands raise for bad input: one line, exit status 2 (anything else is a bug: traceback).
INPUT_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, FileExistsError)


def _error_text(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.strerror}: {exc.filename}"
    return str(exc)


def _interrupted_text(args: argparse.Namespace | None, exc: KeyboardInterrupt) -> str:
    message = getattr(exc, "message", None)  # a StudyInterrupted knows what it saved
    if message:
        return message
    if args is not None and args.command in studies.catalog():
        from experiments.runner.store import saved_trials

        saved, total = saved_trials(args.out)
        return f"{saved}{f'/{total}' if total else ''} trials saved in {args.out}; re-run the same command to resume"
    return "cartdock: interrupted"


def main(argv: list[str] | None = None) -> int:
    args = None
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = build_parser(_chosen(argv)).parse_args(argv)
        return args.func(args)
    except KeyboardInterrupt as exc:
        print(_interrupted_text(args, exc), file=sys.stderr)
        return 130
    except INPUT_ERRORS as exc:
        if args is None and "--traceback" not in argv or args is not None and not args.traceback:
            print(f"cartdock: error: {_error_text(exc)}", file=sys.stderr)
            return 2
        raise
    except Exception as exc:
        from experiments.runner.backends import BackendLostError

        if isinstance(exc, BackendLostError) and not (args is not None and args.traceback):
            print(f"cartdock: error: {exc}; the trials saved so far stay saved: re-run the same command to resume",
                  file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":
    sys.exit(main())
