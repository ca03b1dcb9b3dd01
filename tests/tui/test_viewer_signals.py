"""`handover replay` and `handover watch` under a pseudo-terminal end on a closed terminal or SIGTERM.

A viewer whose terminal went away (an SSH connection dropped) must not go on
running unseen: SIGHUP and SIGTERM end it from inside its loop, the terminal
is restored, and the exit status is 128 + the signal.
"""

from __future__ import annotations

import fcntl
import os
import pty
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs a Linux pseudo-terminal")

EXE = Path(sys.executable).parent / "handover"
KEYBOARD = Path(__file__).parents[1] / "core" / "data" / "keyboard"


def run_until_shown(argv, cwd, cache, mark: bytes):
    env = {**os.environ, "HANDOVER_CACHE": str(cache), "TERM": "xterm-256color"}
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, env=env, start_new_session=True, cwd=cwd)
    os.close(slave)
    out = bytearray()

    def read():
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                return
            if not chunk:
                return
            out.extend(chunk)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    end = time.monotonic() + 60  # a guard against a hung child, not a timing assertion
    while mark not in out and time.monotonic() < end and proc.poll() is None:
        time.sleep(0.05)
    assert mark in out, bytes(out[-2000:])
    return proc, master, out, reader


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
    proc, master, out, reader = run_until_shown(argv, tmp_path, tmp_path / "cache", mark)
    try:
        os.kill(proc.pid, signum)
        code = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        reader.join(timeout=5)
        os.close(master)
    assert code == 128 + signum
    assert b"\x1b[?1049l" in out  # the alternate screen was left: the terminal is usable again
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == \
        (["P02.jsonl"] if command == "watch" else [])
