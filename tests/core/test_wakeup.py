"""A thread's own short time slice: asked for, reported, and nothing else about the thread or the others changed."""

from __future__ import annotations

import os
import sys
import threading

import pytest

from core.study import wakeup
from core.study.wakeup import SLICE_S, ask_slice, current_slice_s, threads_with_slice


def in_thread(job):
    """job() on a thread of its own (a slice asked for there stays there); its result."""
    out = []
    thread = threading.Thread(target=lambda: out.append(job()))
    thread.start()
    thread.join(5)
    return out[0]


def kernel_gives_slices() -> bool:
    return in_thread(ask_slice)


def test_the_asking_thread_gets_the_slice_and_no_other_thread_does():
    before = current_slice_s()
    got, slice_after = in_thread(lambda: (ask_slice(0.0004), current_slice_s()))
    if not got:
        pytest.skip("this kernel does not give the normal policy slices of their own (Linux 6.12+)")
    assert slice_after == pytest.approx(0.0004, abs=1e-9)
    assert current_slice_s() == before and before != pytest.approx(0.0004, abs=1e-9)


def test_the_threads_of_a_process_with_a_slice_are_counted():
    held, go = threading.Event(), threading.Event()

    def job():
        got = ask_slice(0.0002)
        held.set()
        go.wait(5)
        return got

    out = []
    thread = threading.Thread(target=lambda: out.append(job()))
    thread.start()
    held.wait(5)
    counted = threads_with_slice(os.getpid(), 0.0002)
    go.set()
    thread.join(5)
    assert counted == (1 if out[0] else 0)
    assert threads_with_slice(os.getpid(), 0.0002) == 0  # the thread has ended


@pytest.mark.skipif(sys.platform != "linux", reason="per-thread niceness is Linux's")
def test_the_thread_keeps_its_niceness():
    def job():
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 5)  # lowering one's own priority needs no rights
        ask_slice()
        return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    assert in_thread(job) == 5


def test_where_the_call_is_unknown_nothing_is_asked(monkeypatch):
    monkeypatch.setattr(wakeup.platform, "machine", lambda: "sparc64")
    assert in_thread(ask_slice) is False
    assert current_slice_s() is None


def test_the_slice_is_within_what_the_kernel_accepts():
    # Linux takes 0.1 to 100 ms; the stamping threads' turns (reading a key, flushing a write) are far shorter.
    assert 0.0001 <= SLICE_S <= 0.001
    if kernel_gives_slices():
        assert in_thread(lambda: ask_slice(1.0)) is False  # out of range: not what the kernel reports after
