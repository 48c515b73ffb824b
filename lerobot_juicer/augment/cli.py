"""`juicer-augment`: the data tool. Each subcommand is a module with `add_parser(subparsers)`; its parser's
default `run(args) -> int` does the work.

Implemented (DESIGN.md §1): `demos` (scripted demonstrations), `backward` (trajectory augmentation),
`harvest` (collect-and-infer rollouts), `merge` (join datasets). A name in `PLANNED` is not listed as a
subcommand; calling it says so. Adding one = a module + one line in `SUBCOMMANDS`.
"""

from __future__ import annotations

import argparse
import sys

from lerobot_juicer.augment import backward_cmd, demos, harvest, merge

SUBCOMMANDS = [demos, backward_cmd, harvest, merge]
PLANNED: dict[str, str] = {}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="juicer-augment",
        description="Write LeRobotDataset v3 datasets for JUICER: scripted demonstrations, backward trajectory "
        "augmentation, collect-and-infer rollouts, and their merge.",
        epilog=("planned, not implemented yet: " + ", ".join(f"{k} ({v})" for k, v in PLANNED.items()) + ". "
                if PLANNED else "") + "Run `juicer-augment SUBCOMMAND --help` for a subcommand's options.",
    )
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PLANNED:
        print(f"juicer-augment: error: `{argv[0]}` ({PLANNED[argv[0]]}) is not implemented yet; "
              "available: " + ", ".join(m.NAME for m in SUBCOMMANDS), file=sys.stderr)
        return 2
    args = build_parser().parse_args(argv)
    from lerobot_juicer.augment.shards import JuicerDataError

    try:
        return int(args.run(args) or 0)
    except JuicerDataError as e:  # bad input or data: a clear message and exit 2, for every subcommand
        print(f"juicer-augment {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
