"""One writer per session: the lock refuses a second process, names the holder, and dies with it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from core.errors import InputError
from core.study.lock import SessionLock, holder, lock_path

REPO = Path(__file__).resolve().parents[2]

HOLD = """
import sys, time
from core.study.lock import SessionLock
lock = SessionLock.acquire(sys.argv[1], "P10")
print("held", flush=True)
time.sleep(60)
"""


def hold_in_child(folder: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    child = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True, env=env)
    assert child.stdout.readline().strip() == "held"  # waits on the child's word, not on a clock
    return child


def test_a_second_process_is_refused_with_the_holders_pid_and_time(tmp_path):
    child = hold_in_child(tmp_path)
    try:
        with pytest.raises(InputError) as exc:
            SessionLock.acquire(tmp_path, "P10")
        assert f"pid {child.pid}" in str(exc.value) and "since 20" in str(exc.value)
        assert "\n" not in str(exc.value)
        who = holder(tmp_path, "P10")
        assert who is not None and who.pid == child.pid
    finally:
        child.kill()
        child.wait()


def test_sigkill_releases_the_lock(tmp_path):
    child = hold_in_child(tmp_path)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert holder(tmp_path, "P10") is None  # the stale file holds no lock
    with SessionLock.acquire(tmp_path, "P10") as lock:
        assert lock.held
    assert not lock_path(tmp_path, "P10").exists()


def test_holder_never_takes_the_lock_and_a_free_session_has_none(tmp_path):
    assert holder(tmp_path, "P10") is None
    lock = SessionLock.acquire(tmp_path, "P10")
    try:
        # Asking about our own lock must not drop it (POSIX drops a lock on any close of the file).
        assert holder(tmp_path, "P10").pid == os.getpid()
        child = subprocess.run([sys.executable, "-c", "import sys; from core.study.lock import holder; "
                                "h = holder(sys.argv[1], 'P10'); print(h.pid if h else None)", str(tmp_path)],
                               capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(REPO)), timeout=60)
        assert child.stdout.strip() == str(os.getpid())
    finally:
        lock.release()
    lock.release()  # idempotent


def test_an_unwritable_folder_is_one_line(tmp_path):
    with pytest.raises(InputError, match="cannot create the lock file"):
        SessionLock.acquire(tmp_path / "missing", "P10")
