"""``cartdock imitate``: one option per `experiments.imitation.config.ImitateConfig` field, plus --out,
--force, --no-progress and --export. Needs the ``imitate`` extra (Minari)."""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import fields

from experiments.imitation.config import ImitateConfig
from experiments.studies.base import comma_tuple

_HELP = {
    "sets": "comma-separated trial sets the demonstrations are drawn from (paper, hard, robustness), with seeds "
            "of their own",
    "demo_episodes": "expert episodes for behaviour cloning",
    "dagger_iterations": "DAgger rounds after behaviour cloning (0: behaviour cloning only)",
    "dagger_episodes": "episodes per DAgger round",
    "dagger_beta": "round i executes the expert's command with probability beta**i per step, the policy's otherwise",
    "check_episodes": "episodes of a last round driven by the final policy alone (labelled, not trained on), to "
                      "measure it; the saved policy is the round's best measured one (experiments/imitation/dagger.py)",
    "lr_decay": "the learning rate of DAgger round i is learning_rate * lr_decay**i",
    "bc_epochs": "passes over the data in behaviour cloning",
    "dagger_epochs": "passes over the aggregated data after each DAgger round",
    "batch_size": "minibatch size",
    "learning_rate": "Adam's learning rate",
    "validation_share": "share of the episodes held out to measure the loss on",
    "deadzone": "the policy's action dead zone (a stop is any output within it)",
    "net_arch": "comma-separated hidden layer sizes of the policy head",
    "cnn_channels": "comma-separated output channels of the ScanCNN conv layers",
    "cnn_hidden": "width of the ScanCNN layer after the convolutions",
    "seed": "seed of the network, the trial draws and the DAgger mixing",
    "torch_threads": "torch CPU threads",
    "dataset_id": "the Minari dataset id, [NAMESPACE/]NAME-vVERSION",
}


def add_imitate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True,
                        help="output directory: model.zip, model.json (the policy), imitate.json (the training "
                             "record), datasets/ (the Minari dataset); one holding a previous run is refused "
                             "unless --force")
    parser.add_argument("--force", action="store_true", help="replace a previous run's outputs in --out")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars (on stderr)")
    parser.add_argument("--export", default=None, metavar="STEM",
                        help="also write the policy to STEM.zip and STEM.json")
    defaults = ImitateConfig()
    for f in fields(ImitateConfig):
        default = getattr(defaults, f.name)
        flag = "--" + f.name.replace("_", "-")
        if isinstance(default, tuple):
            kind = str if f.name == "sets" else int
            parser.add_argument(flag, dest=f.name, type=comma_tuple(kind), default=default, help=_HELP[f.name])
        else:
            parser.add_argument(flag, dest=f.name, type=type(default), default=default, help=_HELP[f.name])


def main_imitate(args: argparse.Namespace) -> int:
    from experiments.imitation.dagger import imitate

    try:
        import minari  # noqa: F401
    except ImportError:
        raise ValueError("cartdock imitate writes a Minari dataset: install the imitate extra "
                         "(pip install -e '.[imitate]')") from None
    config = ImitateConfig(**{f.name: getattr(args, f.name) for f in fields(ImitateConfig)})
    command = "cartdock " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["imitate"] else None
    record = imitate(config, args.out, force=args.force, progress=not args.no_progress, export=args.export,
                     command=command)
    data = record["dataset"]
    print(f"imitation: {record['wall_time_s']:.0f} s, {data['transitions']} transitions in {data['episodes']} "
          f"episodes ({data['bytes'] / 1e6:.1f} MB), {record['gradient_steps']} gradient steps; wrote "
          f"{args.out}/model.zip, model.json, imitate.json, datasets/{data['id']}"
          + (f"; exported {args.export}.zip" if args.export else ""))
    return 0


class Imitate:
    """The ``cartdock imitate`` tool (`experiments.cli.TOOLS`)."""

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        add_imitate_arguments(parser)

    def run(self, args: argparse.Namespace) -> int:
        return main_imitate(args)
