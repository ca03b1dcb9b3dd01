"""The `handover` command: one sub-command a module in tui/commands/."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from core import __version__
from core.errors import InputError

# Each module defines register(subparsers); it must import nothing heavy at
# module level, so that building the parser (and --help) stays fast.
COMMANDS = ("evaluate", "train", "layouts", "demo", "study", "pilot", "analyze", "power")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="handover",
        description="Confidence-aware robot-to-human control handover: evaluate confidence "
        "metrics, demo policies, run supervision studies and analyse their logs.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"tui.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 0
    # Closing the terminal should end a command like Ctrl+C does, so that
    # commands can save what they hold (session logs flush on the way out).
    try:
        signal.signal(signal.SIGHUP, _hangup)
    except (AttributeError, ValueError):
        pass
    try:
        return int(args.run(args) or 0)
    except InputError as exc:
        print(f"handover: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("handover: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
    except Exception as exc:  # a bug: say so in one line; the traceback on request
        if os.environ.get("HANDOVER_DEBUG"):
            raise
        print(f"handover: internal error: {type(exc).__name__}: {exc} (run with HANDOVER_DEBUG=1 for the traceback)",
              file=sys.stderr)
        return 1


def _hangup(signum, frame):
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
