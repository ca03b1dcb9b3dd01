"""SIGKILL a real `handover study` process mid-round: the journal keeps every event."""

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

from core.study.session import recover_session

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs a Linux pseudo-terminal")


def _drain(fd: int) -> None:
    while True:
        try:
            if not os.read(fd, 65536):
                return
        except OSError:
            return


def _wait_for(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _events(journal: Path) -> list[dict]:
    out = []
    for line in journal.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass  # a line torn by the kill; only ever the last
    return out


def test_sigkill_mid_round_keeps_the_journal(tmp_path):
    exe = Path(sys.executable).parent / "handover"
    sessions = tmp_path / "sessions"
    journal = sessions / "P04.jsonl"
    env = {**os.environ, "HANDOVER_CACHE": str(tmp_path / "cache"), "TERM": "xterm-256color"}
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 160, 0, 0))
    proc = subprocess.Popen(
        [str(exe), "study", "--participant", "P04", "--sessions-dir", str(sessions), "--order", "human,robot",
         "--set", "episodes=300", "--set", "round_s=60", "--pilot"],
        stdin=slave, stdout=slave, stderr=slave, env=env, start_new_session=True, cwd=tmp_path,
    )
    os.close(slave)
    threading.Thread(target=_drain, args=(master,), daemon=True).start()
    try:
        # The journal appears once the policy is ready; then the keys are live.
        _wait_for(journal.exists, 60, "the session journal")
        time.sleep(1.0)
        os.write(master, b"\r")  # start screen: Begin
        _wait_for(lambda: any(e.get("kind") == "onboarding_start" for e in _events(journal)), 20, "onboarding")
        for _ in range(8):  # instruction pages (extra Enters are harmless on the practice screen)
            time.sleep(0.3)
            os.write(master, b"\r")
        _wait_for(lambda: any(e.get("kind") == "practice_start" for e in _events(journal)), 20, "the practice")
        time.sleep(0.5)
        os.write(master, b"n")  # end the practice
        _wait_for(lambda: any(e.get("kind") == "practice_end" for e in _events(journal)), 20, "the practice's end")
        time.sleep(0.5)
        os.write(master, b"\r")  # "get ready" screen: start round 1
        _wait_for(lambda: any(e.get("kind") == "round_start" for e in _events(journal)), 20, "round 1")
        time.sleep(3.0)  # let the robot act for a while
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        os.close(master)

    assert proc.returncode == -signal.SIGKILL
    lines = journal.read_text().splitlines()
    parsed = _events(journal)
    assert len(lines) - len(parsed) <= 1  # at most the last line torn
    robot = [e["event"] for e in parsed if e.get("kind") == "event" and e["event"]["type"] == "robot_action"]
    # 2 actions a second for ~3 s: everything written up to the kill is there, in order.
    assert len(robot) >= 3
    times = [e["t"] for e in robot]
    assert times == sorted(times) and times[-1] >= 1.5
    assert not (sessions / "P04.json").exists() or json.loads((sessions / "P04.json").read_text())["complete"] is False
    # The record rebuilt from the journal is a valid, incomplete session whose
    # cut round is not counted (resume replays it).
    data = recover_session(journal)
    assert data["complete"] is False and data["participant"] == "P04" and data["pilot"] is True
    assert all(r["index"] != 0 or r.get("aborted") for r in data["rounds"])
