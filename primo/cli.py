"""The ``primo`` command line. Each subcommand lives in ``primo/commands/``.

Errors in what the user gave (a broken file, a bad flag value) print one line naming the file
and line or field, and exit 1; usage errors exit 2 (argparse). Never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
from types import ModuleType

from primo import __version__

COMMAND_MODULES = ("motion_commands", "retarget_commands", "render_commands", "train_commands", "transfer_commands",
                   "service_commands")
# The service's commands parse without the other modules: `primo serve`'s process (the API) then
# imports neither MuJoCo nor torch (their parsers' choices and defaults come from motion/).
LIGHT_COMMANDS = {"serve": "service_commands", "jobs": "service_commands"}
# Commands that train: SIGINT and SIGTERM stop them at an iteration's end with the checkpoint written.
TRAINING_COMMANDS = ("pretrain", "transfer", "compare")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interrupt so that training writes its checkpoint as on Ctrl-C."""


def _terminated(signum, frame):
    raise Terminated


def stop_on_signals() -> None:
    """Make SIGINT and SIGTERM interrupt a training command.

    A command started in the background of a non-interactive shell (``primo pretrain ... &`` in a
    script) inherits an ignored SIGINT, so ``kill -INT`` would do nothing; batch schedulers (SLURM,
    Kubernetes, ``timeout``) stop a job with SIGTERM, which would kill it without a checkpoint.
    """
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _terminated)


def command_modules(argv: list[str] | None = None) -> list[ModuleType]:
    """The command modules to build the parser from: only the service's for ``serve`` and
    ``jobs``, every one otherwise (``primo --help`` lists them all)."""
    names = [LIGHT_COMMANDS[argv[0]]] if argv and argv[0] in LIGHT_COMMANDS else COMMAND_MODULES
    return [importlib.import_module(f"primo.commands.{n}") for n in names]


def build_parser(modules: list[ModuleType] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="primo",
        description="primo: motion capture to simulator-ready reference motion, and MCP motor primitives.",
    )
    parser.add_argument("--version", action="version", version=f"primo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in modules if modules is not None else command_modules():
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from_process = argv is None  # the process's own command line: signal handlers are ours to set
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(command_modules(argv))
    args = parser.parse_args(argv)
    if from_process and args.command in TRAINING_COMMANDS:
        stop_on_signals()
    try:
        return int(args.run(args) or 0)
    except (ValueError, KeyError, OSError, FloatingPointError) as e:  # MotionFormatError is a ValueError
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        if isinstance(e, OSError) and e.filename and str(e.filename) not in msg:
            msg = f"{e.filename}: {e.strerror or msg}"
        print(f"primo {args.command}: error: {msg}", file=sys.stderr)
        return 1
    except Terminated:
        print(f"primo {args.command}: terminated (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"primo {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
