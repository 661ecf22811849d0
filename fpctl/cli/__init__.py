"""The ``fpctl`` command line.

One module per command group, each adding its sub-commands to the parser:

- :mod:`fpctl.cli.inspect` — ``model`` (the arm's dynamics at a state),
  ``episode`` (one episode of the environment), ``controllers``;
- :mod:`fpctl.cli.evaluate` — ``compare`` (the task §7 protocol), ``rollout``, ``tune``;
- :mod:`fpctl.cli.learn` — ``train``, ``sweep``, ``export``, ``plot``.

Every command takes ``--config FILE.toml`` and ``--set section.field=value``
where it uses the task configuration. Bad input (any
:class:`~fpctl.errors.FpctlError`) is reported in one line naming the field,
with exit status 2; anything else is a bug and shows its traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from fpctl.cli import evaluate, inspect, learn
from fpctl.cli._common import check_shared_options
from fpctl.errors import FpctlError

__all__ = ["build_parser", "main"]

_GROUPS = (inspect, evaluate, learn)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also used to generate the CLI reference)."""
    from fpctl import __version__

    parser = argparse.ArgumentParser(prog="fpctl", description="Force–position control of a planar arm (the "
                                     "paper's two links, or any from URDF): the model, the environment and "
                                     "controllers compared on it.")
    parser.add_argument("--version", action="version", version=f"fpctl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in _GROUPS:
        group.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``fpctl`` with ``argv`` (default: the process's); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_shared_options(args)
        return int(args.func(args))
    except FpctlError as exc:
        print(f"fpctl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`fpctl model --json | head`): stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 1
