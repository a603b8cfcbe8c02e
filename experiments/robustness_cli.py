"""``cartdock robustness``: its options and what it prints (the suite is `experiments.robustness`)."""

from __future__ import annotations

import argparse


def comma_names(text: str) -> list[str]:
    """"a,b,,c" -> ["a", "b", "c"]: a comma-separated option."""
    return [t for t in text.split(",") if t]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from experiments.cli import _add_backend_arguments, _add_run_arguments, _positive_int
    from experiments.robustness import DEFAULT_N, FAMILIES, METHODS, QUICK_N

    parser = sub.add_parser("robustness", help="the robustness suite: families of hard trials beyond the paper's "
                                               "protocol x GR/PID, GR/PID+EKF, GR/PPO, CL/PID; table, figure, report")
    parser.add_argument("--out", default="results/robustness", metavar="DIR",
                        help="results folder: created if missing; a re-run resumes the trials saved there")
    parser.add_argument("--jobs", type=_positive_int, default=2, help="parallel workers (local processes or Ray CPUs)")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_N} trials per family (CI)")
    parser.add_argument("--n", type=_positive_int, default=None,
                        help=f"trials per family (default {DEFAULT_N}; {QUICK_N} with --quick)")
    parser.add_argument("--families", type=comma_names, default=None, metavar="A,B",
                        help=f"comma-separated families (default: all): {', '.join(FAMILIES)}")
    parser.add_argument("--methods", type=comma_names, default=None, metavar="A,B",
                        help=f"comma-separated LOCALIZER/CONTROLLER[+FILTER] labels (default: {', '.join(METHODS)})")
    parser.add_argument("--seed", type=int, default=0, help="base seed of every family's draws and trial seeds")
    parser.add_argument("--no-prior", action="store_true",
                        help="run the localizers without the navigation prior (the paper's, prior-free)")
    _add_run_arguments(parser, "a suite run with other settings")
    _add_backend_arguments(parser)
    return parser


def run_command(args: argparse.Namespace) -> int:
    from experiments.cli import _start_study, _study_closing
    from experiments.robustness import FAMILIES, METHODS, run_robustness
    from experiments.robustness_summary import markdown, table, targets_text

    if args.n is not None and args.quick:
        raise ValueError("--n and --quick exclude each other (--quick is a few trials per family)")
    _start_study(args)
    families = tuple(FAMILIES) if args.families is None else args.families
    methods = METHODS if args.methods is None else args.methods
    summary = run_robustness(args.out, families, methods, args.n, args.jobs, args.seed,
                             prior=not args.no_prior, quick=args.quick, progress=not args.no_progress,
                             backend=args.backend, address=args.address)
    print(markdown(*table(summary)))
    print("\n".join(targets_text(summary)))
    print(_study_closing(args, summary))
    return 0
