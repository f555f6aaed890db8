"""Entry point of `oc-mappo`. Each subcommand is a module with `register(subparsers)` that sets
`func` on its parser; errors in what the user typed come back as one clear line, exit code 2."""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from .. import __version__

SUBCOMMANDS = ("train", "improve", "eval", "ga", "bench", "render", "plot", "sweep", "export")


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error: what is wrong and where to look, not the whole usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# a config's own error names its field; the user typed the flag
_FIELD = re.compile(r"^(?:TrainConfig|EnvParams|D3QNConfig|GAConfig)\.(\w+): ")


def flag_error(message: str) -> str:
    """'TrainConfig.num_envs: must be ...' -> '--num-envs: must be ...'."""
    return _FIELD.sub(lambda m: "--" + m.group(1).replace("_", "-") + ": ", message)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="oc-mappo",
        description="OC-MAPPO multi-UAV cooperative search in JAX: train, evaluate, plan, benchmark, draw.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:  # a subcommand that cannot be imported is a broken install: let it raise
        importlib.import_module(f"oc_mappo_jax.cli.{name}_cmd").register(sub)
    parser.set_defaults(subparsers=sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # named by the subcommand that was given them, as its own errors are
        args.subparsers.choices[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    from ..training import compile_cache

    compile_cache.enable()
    try:
        rc = args.func(args)
    except ValueError as e:
        print(f"oc-mappo {args.command}: error: {flag_error(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C outside a training block (those stop at the block's end themselves)
        print(f"\noc-mappo {args.command}: interrupted{_resume_hint(args)}", file=sys.stderr)
        return 130
    return int(rc or 0)


def _resume_hint(args) -> str:
    """How to continue what was interrupted, for the commands that can."""
    if args.command == "sweep":
        return f"; continue it by running the same command with --resume (--out {args.out})"
    if args.command == "train" and (getattr(args, "resume", None) or getattr(args, "out", None)):
        return f"; continue it with: oc-mappo train --resume {args.resume or args.out}"
    if args.command == "improve" and (getattr(args, "resume", None) or getattr(args, "out", None)):
        return f"; continue it from its last round with: oc-mappo improve --resume {args.resume or args.out}"
    return ""


if __name__ == "__main__":
    sys.exit(main())
