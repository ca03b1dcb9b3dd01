"""`handover replay` and `handover watch` under a pseudo-terminal end on a closed terminal or SIGTERM.

A viewer whose terminal went away (an SSH connection dropped) must not go on
running unseen: SIGHUP and SIGTERM end it from inside its loop, the terminal
is restored, and the exit status is 128 + the signal.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest
from pty_session import EXE, Terminal

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs a Linux pseudo-terminal")

KEYBOARD = Path(__file__).parents[1] / "core" / "data" / "keyboard"


@pytest.mark.parametrize("signum", [signal.SIGHUP, signal.SIGTERM])
@pytest.mark.parametrize("command", ["replay", "watch"])
def test_a_viewer_ends_on_a_signal_and_restores_the_terminal(tmp_path, command, signum):
    if command == "replay":
        argv = [str(EXE), "replay", str(KEYBOARD / "P02.json"), "--no-heatmap"]
        mark = b"event"
    else:
        (tmp_path / "P02.jsonl").write_bytes((KEYBOARD / "P02.jsonl").read_bytes())
        argv = [str(EXE), "watch", str(tmp_path)]
        mark = b"complete"
    term = Terminal(argv, tmp_path, tmp_path / "cache", size=(80, 24))
    try:
        term.wait_for(lambda: mark in term.out, 60, f"{mark!r} on the screen")
        os.kill(term.proc.pid, signum)
    finally:
        code = term.finish(timeout=30)
    assert code == 128 + signum
    assert b"\x1b[?1049l" in term.out  # the alternate screen was left: the terminal is usable again
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == \
        (["P02.jsonl"] if command == "watch" else [])
