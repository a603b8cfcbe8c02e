"""The ``cartdock`` command line."""

from __future__ import annotations

import argparse
import math
import sys

import dock_env


def _demo(args: argparse.Namespace) -> int:
    from experiments.demo import run_demo

    summary = run_demo(args.out, scenario=args.scenario, localizer=args.localizer, seed=args.seed,
                       start_offset=(args.start_y_mm / 1000, math.radians(args.start_yaw_deg)))
    verdict = "docked" if summary["success"] else "FAILED"
    print(f"{verdict} in {summary['steps']} steps: x_err {summary['x_err_mm']:+.1f} mm, "
          f"y_err {summary['y_err_mm']:+.1f} mm, yaw_err {summary['yaw_err_deg']:+.2f} deg")
    print(f"wrote {args.out}/demo.png, demo.gif, demo.json")
    return 0 if summary["success"] else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cartdock", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="one docking episode written as PNG + GIF")
    demo.add_argument("--out", default="results/demo")
    demo.add_argument("--scenario", default="DC", choices=dock_env.SCENARIOS)
    demo.add_argument("--localizer", default="oracle", choices=("oracle", "gr", "cl"))
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--start-y-mm", type=float, default=50.0)
    demo.add_argument("--start-yaw-deg", type=float, default=10.0)
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
