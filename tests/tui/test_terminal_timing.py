"""The output thread stamps a frame or a bell only once everything before it reached the terminal."""

from __future__ import annotations

import asyncio
import io
import os
import sys
import threading

import pytest
from textual.app import App
from textual.drivers.linux_driver import LinuxDriver

from core.study.wakeup import SLICE_S
from tui import terminal_timing
from tui.terminal_timing import BEL, SWITCH_INTERVAL_S, StampedWriter, StampingDriver


class Recording(io.StringIO):
    """A terminal file that remembers what had been flushed at each flush."""

    def __init__(self) -> None:
        super().__init__()
        self.flushed: list[str] = []

    def flush(self) -> None:
        self.flushed.append(self.getvalue())


def test_a_mark_is_stamped_as_its_write_starts_and_reported_once_everything_before_it_was_flushed():
    # The stamp is taken just before the write that carries the mark's text (a BEL): a stamp after the write
    # would also count the wait for the interpreter lock, which the drawing thread may hold.
    out = Recording()
    reports: list[tuple[list, float, str]] = []
    seen_at_stamp: list[str] = []
    done = threading.Event()

    def report(callbacks, t):
        reports.append((callbacks, t, out.getvalue()))
        if len(reports) == 2:
            done.set()

    ticks = iter(range(100, 200))

    def clock() -> float:
        seen_at_stamp.append(out.getvalue())
        return float(next(ticks))

    writer = StampedWriter(out, report, clock=clock)
    writer.start()
    writer.write("frame one")
    writer.mark(["a"])
    writer.mark(["b", "c"], "\x07")
    writer.write("after")
    assert done.wait(5)
    writer.stop()
    assert [r[0] for r in reports] == [["a"], ["b", "c"]]
    assert reports[0][2] == "frame one" and reports[1][2] == "frame one\x07"  # reported once flushed
    assert seen_at_stamp == ["frame one", "frame one"]  # the bell's stamp: before its BEL was written
    assert "frame one\x07" in out.flushed  # the BEL was flushed with its mark, before "after" was written
    assert reports[0][1] < reports[1][1]
    assert out.getvalue() == "frame one\x07after"


def test_a_terminal_that_went_away_drops_output_without_blocking_or_reporting():
    read, write = os.pipe()
    os.close(read)  # nobody reads: every write fails (EPIPE)
    file = os.fdopen(write, "w")
    reports = []
    writer = StampedWriter(file, lambda callbacks, t: reports.append(callbacks))
    writer.start()
    for _ in range(200):  # far more than the queue holds: the thread keeps draining it
        writer.write("x" * 10_000)
        writer.mark(["never"])
    writer.stop()
    assert not writer.is_alive() and writer.broken and reports == []


@pytest.fixture
def no_terminal(monkeypatch):
    """The stamping driver's own parts, without Textual's Linux driver taking a terminal."""
    monkeypatch.setattr(LinuxDriver, "start_application_mode", lambda self: None)
    monkeypatch.setattr(LinuxDriver, "close", lambda self: None)


def test_the_stamping_driver_shortens_the_thread_switch_interval_while_it_runs(no_terminal):
    # The input and output threads stamp once they hold the interpreter lock again; a frame being drawn keeps
    # it at most one switch interval. The driver shortens it for its run and gives back the one it found.
    before = sys.getswitchinterval()
    assert SWITCH_INTERVAL_S < before <= 0.005 + 1e-9

    async def run() -> tuple[float, float]:
        driver = StampingDriver(App())
        driver.start_application_mode()
        running = sys.getswitchinterval()
        driver.close()
        return running, sys.getswitchinterval()

    assert asyncio.run(run()) == (SWITCH_INTERVAL_S, before)


def test_a_bell_for_a_screen_not_drawn_yet_follows_the_next_frame(no_terminal):
    # The alarm raised at a round's spawn: its bell goes out right after the round's first frame, not before it.
    async def run() -> tuple[str, list[tuple[str, str]]]:
        driver = StampingDriver(App())
        driver.start_application_mode()
        assert driver._stamped is not None
        driver._stamped.stop()
        out = Recording()
        driver._stamped = StampedWriter(out, driver._report)  # a terminal this test reads
        driver._stamped.start()
        heard: list[tuple[str, str]] = []
        driver.ring_bell(lambda t: heard.append(("with the frame", out.getvalue())), with_next_frame=True)
        driver.write("first frame")
        driver.flush()  # Textual ends each frame with this

        async def heard_of(n: int) -> None:
            for _ in range(5000):  # a guard against a hung writer, not a timing assertion
                if len(heard) == n:
                    return
                await asyncio.sleep(0.001)

        await heard_of(1)
        driver.ring_bell(lambda t: heard.append(("at once", out.getvalue())))
        await heard_of(2)
        driver.close()
        return out.getvalue(), heard

    written, heard = asyncio.run(run())
    assert written == "first frame" + BEL + BEL
    assert heard == [("with the frame", "first frame" + BEL), ("at once", "first frame" + BEL + BEL)]


def test_the_input_and_output_threads_ask_for_short_time_slices(no_terminal, monkeypatch):
    # The threads that take the stamps, and only they: each asks on its own thread (core.study.wakeup).
    asked: list[tuple[str, float]] = []

    def ask(slice_s=SLICE_S):
        asked.append((threading.current_thread().name, slice_s))
        return True

    monkeypatch.setattr(terminal_timing, "ask_slice", ask)
    monkeypatch.setattr(LinuxDriver, "run_input_thread", lambda self: None)

    async def run() -> StampingDriver:
        driver = StampingDriver(App())
        driver.start_application_mode()
        reader = threading.Thread(target=driver.run_input_thread, name="textual-input")
        reader.start()
        reader.join(5)
        assert driver._stamped is not None
        writer = driver._stamped
        driver.close()
        assert writer.short_slice
        return driver

    driver = asyncio.run(run())
    assert driver.input_short_slice
    assert sorted(asked) == [("handover-output", SLICE_S), ("textual-input", SLICE_S)]
