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
COMMANDS = ("evaluate", "sweep", "train", "layouts", "demo", "study", "pilot", "sessions", "analyze", "export",
            "power", "lifelong", "learn", "replay", "watch")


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
    # Ctrl+C is clean from the first instruction on: while the parser is
    # built (it imports every command module) as much as while a command runs.
    try:
        return _main(argv)
    except KeyboardInterrupt:
        return _interrupted()


def _interrupted() -> int:
    try:
        print("handover: interrupted", file=sys.stderr)
    except (OSError, KeyboardInterrupt):
        pass
    return 130


def _caused_by_interrupt(exc: BaseException) -> bool:
    """True when exc wraps a KeyboardInterrupt (numpy turns one during its import into ImportError)."""
    seen = 0
    cur: BaseException | None = exc
    while cur is not None and seen < 20:
        if isinstance(cur, KeyboardInterrupt):
            return True
        cur = cur.__cause__ or cur.__context__
        seen += 1
    return False


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 0
    _INTERRUPTED.clear()
    previous_sigint = None
    try:
        # Closing the terminal should end a command like Ctrl+C does, so that
        # commands can save what they hold (session logs flush on the way out).
        signal.signal(signal.SIGHUP, _hangup)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous_sigint = signal.signal(signal.SIGINT, _sigint)
    except (AttributeError, ValueError):
        pass
    try:
        return _run(args)
    finally:
        if previous_sigint is not None:
            try:
                signal.signal(signal.SIGINT, previous_sigint)
            except ValueError:
                pass


def _run(args) -> int:
    try:
        code = int(args.run(args) or 0)
        # Python drops a KeyboardInterrupt raised inside some internal
        # callbacks (an import lock's, a weakref's): the command then ran on
        # to the end, but the user did press Ctrl+C.
        return _interrupted() if _INTERRUPTED else code
    except InputError as exc:
        print(f"handover: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted()
    except BrokenPipeError:
        return 1
    except Exception as exc:  # a bug: say so in one line; the traceback on request
        if _INTERRUPTED or _caused_by_interrupt(exc):
            return _interrupted()
        if os.environ.get("HANDOVER_DEBUG"):
            raise
        text = " ".join(str(exc).split())
        if len(text) > 300:
            text = text[:297] + "..."
        print(f"handover: internal error: {type(exc).__name__}: {text} (run with HANDOVER_DEBUG=1 for the traceback)",
              file=sys.stderr)
        return 1


_INTERRUPTED: list[int] = []
"""Signals received (SIGINT); non-empty once the user pressed Ctrl+C."""


def interrupted() -> bool:
    """True once Ctrl+C was pressed, even if the KeyboardInterrupt was swallowed on the way."""
    return bool(_INTERRUPTED)


def _sigint(signum, frame):
    _INTERRUPTED.append(signum)
    raise KeyboardInterrupt


def _hangup(signum, frame):
    raise KeyboardInterrupt


if __name__ == "__main__":
    sys.exit(main())
