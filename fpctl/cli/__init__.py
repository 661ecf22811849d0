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

__all__ = ["Terminated", "build_parser", "main", "os_error"]

_GROUPS = (inspect, evaluate, learn)


class _Parser(argparse.ArgumentParser):
    """argparse's parser, whose errors are one line (argparse's own print its usage first); its subcommands'
    parsers are of this class too."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} ({self.prog} --help lists the options)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also used to generate the CLI reference)."""
    from fpctl import __version__

    parser = _Parser(prog="fpctl", description="Force–position control of a planar arm (the "
                                     "paper's two links, or any from URDF): the model, the environment and "
                                     "controllers compared on it.")
    parser.add_argument("--version", action="version", version=f"fpctl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in _GROUPS:
        group.add_parsers(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is so that it stops as after Ctrl-C: pools stopped, files whole."""


#: What an interrupted command leaves, by command (default: nothing half-written).
_KEPT = {
    "train": "the run's last checkpoint is kept: the same command with --resume goes on from it",
    "sweep": "finished points and checkpoints are kept: the same command goes on from them",
    "robustness": "finished points are kept: the same command goes on from them",
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``fpctl`` with ``argv`` (default: the process's); returns the exit status.

    Exit status 2: input fpctl cannot use (one line naming the field). 1: the
    operating system refused (a full disk, no permission: one line naming the path
    and the error). 130 after Ctrl-C, 143 after SIGTERM: the command stops, its
    worker processes with it, and what it had finished is kept.
    """
    import os
    import signal
    import threading

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0), or input argparse refuses (2, in one line)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    # Every Python process fpctl starts (worker pools, multiprocessing's resource tracker, torch's compiler
    # probes) gets an interpreter that does not put the current folder on sys.path: a folder holding a
    # ctypes.py runs nothing. `module:Class` controllers are still found there (fpctl.controllers.get_spec).
    safe_path = os.environ.get("PYTHONSAFEPATH")
    os.environ["PYTHONSAFEPATH"] = "1"
    main_thread = threading.current_thread() is threading.main_thread()
    if main_thread:
        previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        check_shared_options(args)
        return int(args.func(args))
    except FpctlError as exc:
        print(f"fpctl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`fpctl model --json | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 1
    except KeyboardInterrupt as exc:
        what = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        kept = _KEPT.get(args.command, "nothing half-written is left (results are written whole)")
        print(f"fpctl {args.command}: {what}; {kept}", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except OSError as exc:
        print(f"fpctl {args.command}: error: {os_error(exc)}", file=sys.stderr)
        return 1
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        if safe_path is None:
            os.environ.pop("PYTHONSAFEPATH", None)
        else:
            os.environ["PYTHONSAFEPATH"] = safe_path


def _terminated(signum: int, frame: object) -> None:
    raise Terminated


def os_error(exc: OSError) -> str:
    """One line for an error of the operating system: the path(s), what went wrong and the errno's name.

    >>> import errno
    >>> os_error(OSError(errno.ENOSPC, "No space left on device", "out/x/summary.json"))
    'out/x/summary.json: No space left on device (ENOSPC); what was there before is kept'
    """
    import errno

    paths = " -> ".join(str(p) for p in (exc.filename, exc.filename2) if p is not None)
    reason = exc.strerror or str(exc) or type(exc).__name__
    code = f" ({errno.errorcode.get(exc.errno, exc.errno)})" if exc.errno else ""
    return f"{paths + ': ' if paths else ''}{reason}{code}; what was there before is kept"
