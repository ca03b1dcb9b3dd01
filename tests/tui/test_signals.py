"""Signals to a real `handover study` under a pseudo-terminal.

SIGTERM mid-round is treated like a closed terminal: the journal is closed
with every event, the terminal is restored (alternate screen left, mouse
reporting off, cursor shown) and the resume hint is printed once; a signal
while the policy trains stops the training with the app (no orphan).
"""

from __future__ import annotations

import fcntl
import json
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


class Terminal:
    """A pty running one command; everything it prints is kept."""

    def __init__(self, argv: list[str], cwd: Path, cache: Path):
        env = {**os.environ, "HANDOVER_CACHE": str(cache), "TERM": "xterm-256color"}
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 160, 0, 0))
        self.proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, env=env,
                                     start_new_session=True, cwd=cwd)
        os.close(slave)
        self.out = bytearray()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except OSError:
                return
            if not chunk:
                return
            self.out.extend(chunk)

    def wait_for(self, predicate, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout  # a guard against a hung child, not a timing assertion
        while time.monotonic() < end:
            if predicate():
                return
            if self.proc.poll() is not None:
                raise AssertionError(f"exited ({self.proc.returncode}) while waiting for {what}: {self.text()[-2000:]}")
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}")

    def press(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def text(self) -> str:
        return self.out.decode("utf-8", "replace")

    def finish(self, timeout: float = 30) -> int:
        try:
            code = self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
            self._reader.join(timeout=5)
            os.close(self.master)
        return code


def events(journal: Path) -> list[dict]:
    out = []
    for line in journal.read_text().splitlines() if journal.exists() else []:
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return out


def kinds(journal: Path) -> list[str]:
    return [e.get("kind") for e in events(journal)]


def into_round(term: Terminal, journal: Path) -> None:
    """Start screen, instructions, practice, then round 1."""
    term.wait_for(journal.exists, 90, "the session journal")
    time.sleep(1.0)
    term.press(b"\r")
    term.wait_for(lambda: "onboarding_start" in kinds(journal), 20, "onboarding")
    for _ in range(8):
        time.sleep(0.3)
        term.press(b"\r")
    term.wait_for(lambda: "practice_start" in kinds(journal), 20, "the practice")
    time.sleep(0.5)
    term.press(b"n")
    term.wait_for(lambda: "practice_end" in kinds(journal), 20, "the practice's end")
    time.sleep(0.5)
    term.press(b"\r")
    term.wait_for(lambda: "round_start" in kinds(journal), 20, "round 1")
    time.sleep(1.5)


def study(tmp_path: Path, *extra: str) -> tuple[Terminal, Path]:
    sessions = tmp_path / "sessions"
    argv = [str(EXE), "study", "--participant", "P04", "--sessions-dir", str(sessions), "--order", "human,robot",
            "--set", "round_s=60", "--pilot", *extra]
    return Terminal(argv, tmp_path, tmp_path / "cache"), sessions / "P04.jsonl"


@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_mid_round_restores_the_terminal_and_keeps_the_journal(tmp_path, signum, status):
    term, journal = study(tmp_path, "--set", "episodes=300")
    try:
        into_round(term, journal)
        robot_before = sum(1 for e in events(journal) if e.get("kind") == "event")
        os.killpg(term.proc.pid, signum)
    finally:
        code = term.finish()
    assert code == status
    out = term.text()
    tail = out[out.rfind("\x1b[?1049h"):]  # what came after entering the alternate screen
    assert "\x1b[?1049l" in tail  # alternate screen left
    assert "\x1b[?25h" in tail  # cursor shown
    assert "\x1b[?1000l" in tail or "\x1b[?1003l" in tail  # mouse reporting off
    assert out.count("resume with: handover study --resume P04") == 1
    assert "Traceback" not in out
    k = kinds(journal)
    assert k[-2:] == ["round_aborted", "close"]  # closed cleanly, the round marked for replay
    assert sum(1 for e in events(journal) if e.get("kind") == "event") >= robot_before


def test_closing_the_terminal_while_training_stops_the_training(tmp_path):
    # Far more episodes than the test waits for: only a stopped training ends the process in time.
    term, journal = study(tmp_path, "--set", "episodes=900000000")
    try:
        term.wait_for(lambda: "Training the robot" in term.text(), 90, "the training to start")
        time.sleep(1.0)
        os.killpg(term.proc.pid, signal.SIGHUP)
        code = term.finish(timeout=30)
    except BaseException:
        term.finish(timeout=1)
        raise
    assert code == 129
    assert "interrupted before the session started; nothing was recorded" in term.text()
    assert not journal.exists()
    # No process of the session is left behind (the whole process group is gone).
    with pytest.raises(ProcessLookupError):
        os.killpg(term.proc.pid, 0)
