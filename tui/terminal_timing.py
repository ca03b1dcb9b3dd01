"""When the terminal got what the app wrote, and when a key's bytes arrived.

A timed study needs the instants a participant could see or hear something
and the instants their keys came in, not the instants the app got round to
them. This module is the one place that knows how Textual moves bytes:

- Keys. Textual's input thread reads the terminal and parses each key into
  an `events.Key` at once; every Textual message records its creation time
  (`Message.time`, on `EVENT_CLOCK`). A key's stamp is therefore taken in
  the input thread within microseconds of its bytes arriving, before the
  event loop (frames, timers, other keys) gets to it; `key_stamp` reads it.
- Frames and bells. `StampingDriver` is Textual's Linux driver with its own
  output thread: it writes in the same order as Textual's and, for a write
  someone waits on, stamps the moment just before the write that carries
  it to the terminal and flushes it (`after_next_frame`, `ring_bell`).
  Before, not after: a write to a terminal that reads takes microseconds,
  but a stamp after it waits for Python's interpreter lock again, which
  the thread drawing the next frame may hold while other processes have
  the cores (up to 20 ms seen with eight sessions on two cores). Textual
  ends every frame it draws with `Driver.flush()`, so "the next flush" is
  the frame composed after the call: it shows everything changed before
  it.
- Turns on the CPU. Both threads ask the kernel for a short time slice
  (`core.study.wakeup`), so that they run soon after their bytes arrive or
  their write returns even while other processes (other participants'
  sessions on the same host) hold the cores.

Written against Textual 8.2.8 (constraints.txt). What it relies on beyond
Textual's documented API: `Message.time` is set from
`textual._time.get_time` (time.monotonic on Linux and macOS) when the
message is built; `App._driver` holds the driver (Textual has no public
accessor); `LinuxDriver` writes through `write()` only, ends each frame
with `flush()`, and its input thread runs `run_input_thread()`. Headless
runs (`App.run_test`) use Textual's headless driver: nothing is written, so
no frame or bell is stamped and keys are stamped by the app's clock when
handled.
"""

from __future__ import annotations

import asyncio
import queue
import sys
import threading
import time
from collections.abc import Callable
from typing import IO, Any

from textual.app import App
from textual.drivers.linux_driver import LinuxDriver
from textual.message import Message

from core.study.wakeup import ask_slice

TEXTUAL_VERSION = "8.2.8"
"""The Textual release this module was written against."""

EVENT_CLOCK: Callable[[], float] = time.monotonic
"""The clock Textual stamps its messages with on Linux and macOS (`Message.time`)."""

BEL = "\x07"
MAX_QUEUED_WRITES = 30
"""Writes waiting for the terminal before the app blocks (Textual's own bound: a slow terminal slows the app
instead of filling its memory)."""

SWITCH_INTERVAL_S = 0.0005
"""Python's thread switch interval while a stamping driver runs (Python's default: 5 ms). The input and
output threads take their stamps only once they hold the interpreter lock again after their read or write
returned; with the default, a frame being drawn on the event loop could keep them waiting, and their stamps
late, by up to 5 ms."""

Stamped = Callable[[float], None]
"""Called on the event loop with the `EVENT_CLOCK` time the write carrying something to the terminal began."""


def key_stamp(message: Message) -> float:
    """The `EVENT_CLOCK` time Textual built this message (a key: when its bytes were read)."""
    return float(message.time)


def stamps_keys(clock: Callable[[], float]) -> bool:
    """True when an app running on `clock` can take key stamps from Textual's messages (same clock)."""
    return clock is EVENT_CLOCK and sys.platform != "win32"


def stamping_driver(app: App[Any]) -> StampingDriver | None:
    """The app's driver when it stamps its writes (None headless or with another driver)."""
    driver = getattr(app, "_driver", None)  # Textual 8.2.8: no public accessor for the driver
    return driver if isinstance(driver, StampingDriver) else None


def after_next_frame(app: App[Any], callback: Stamped) -> bool:
    """Call back with the time the next frame is written; False when nothing is written (headless)."""
    driver = stamping_driver(app)
    if driver is None:
        return False
    driver.after_next_frame(callback)
    return True


def ring_bell(app: App[Any], callback: Stamped | None = None, with_next_frame: bool = False) -> bool:
    """Ring the terminal bell now (or right after the next frame); call back with the time the BEL was written.

    `with_next_frame`: the BEL follows the next frame the app writes, for a
    bell whose cause is not on the screen yet (the frame is the screen's first).
    False (and no call back) when nothing is written: a headless app, or
    another driver (which gets Textual's own `App.bell()`).
    """
    driver = stamping_driver(app)
    if driver is None:
        app.bell()
        return False
    driver.ring_bell(callback, with_next_frame=with_next_frame)
    return True


class _Mark:
    """A point in the output: stamp, write `text` (a BEL) and flush everything before it, then call back."""

    __slots__ = ("callbacks", "text")

    def __init__(self, callbacks: list[Stamped], text: str = "") -> None:
        self.callbacks = callbacks
        self.text = text


class StampedWriter(threading.Thread):
    """Writes text to the terminal in order on its own thread, stamping the flushes it is asked to."""

    def __init__(self, file: IO[str], report: Callable[[list[Stamped], float], None],
                 clock: Callable[[], float] = EVENT_CLOCK) -> None:
        super().__init__(daemon=True, name="handover-output")
        self._queue: queue.Queue[str | _Mark | None] = queue.Queue(MAX_QUEUED_WRITES)
        self._file = file
        self._report = report
        self._clock = clock
        self.broken = False
        """A write failed (the terminal went away): later output is dropped, nothing blocks."""
        self.short_slice = False
        """The kernel gave this thread a short time slice (core.study.wakeup): it stamps a flush promptly."""

    def write(self, text: str) -> None:
        self._queue.put(text)

    def mark(self, callbacks: list[Stamped], text: str = "") -> None:
        """Stamp here in the output (`text` is written with the mark, so that no flush comes between them)."""
        self._queue.put(_Mark(callbacks, text))

    def run(self) -> None:
        self.short_slice = ask_slice()
        get, empty = self._queue.get, self._queue.empty
        while True:
            item = get()
            if item is None:
                break
            if isinstance(item, _Mark):
                # Stamped as the write that carries it starts (see the module's docstring).
                t = self._clock()
                self._write(item.text)
                if self._flush():
                    self._report(item.callbacks, t)
                continue
            self._write(item)
            if empty():
                self._flush()
        self._flush()

    def _write(self, text: str) -> None:
        if text and not self.broken:
            try:
                self._file.write(text)
            except (OSError, ValueError):
                self.broken = True

    def _flush(self) -> bool:
        if self.broken:
            return False
        try:
            self._file.flush()
        except (OSError, ValueError):
            self.broken = True
            return False
        return True

    def stop(self) -> None:
        """Write what is queued, then end the thread."""
        self._queue.put(None)
        self.join(timeout=5)


class StampingDriver(LinuxDriver):
    """Textual's Linux driver, writing through a `StampedWriter` (pass as `App(driver_class=...)`)."""

    def __init__(self, app: App[Any], **kwargs: Any) -> None:
        super().__init__(app, **kwargs)
        self._stamped: StampedWriter | None = None
        self._frame_waiters: list[Stamped] = []
        self._bells_after_frame: list[Stamped | None] = []
        self._stamp_loop: asyncio.AbstractEventLoop | None = None
        self._switch_interval: float | None = None
        self.input_short_slice = False
        """The kernel gave the input thread a short time slice (core.study.wakeup): keys are stamped promptly
        also while other processes hold the core."""

    def run_input_thread(self) -> None:
        # Textual's input thread (its target calls this): the thread whose messages stamp the keys.
        self.input_short_slice = ask_slice()
        super().run_input_thread()

    def start_application_mode(self) -> None:
        self._stamp_loop = asyncio.get_running_loop()
        if self._switch_interval is None:
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        if self._stamped is None or not self._stamped.is_alive():
            # The same file Textual's own output thread writes to (LinuxDriver draws on stderr).
            self._stamped = StampedWriter(sys.__stderr__, self._report)  # type: ignore[arg-type]
            self._stamped.start()
        super().start_application_mode()

    def write(self, data: str) -> None:
        if self._stamped is None:
            super().write(data)
        else:
            self._stamped.write(data)

    def flush(self) -> None:
        # Textual calls this at the end of every frame it writes.
        if self._stamped is None:
            return
        if self._frame_waiters:
            waiters, self._frame_waiters = self._frame_waiters, []
            self._stamped.mark(waiters)
        if self._bells_after_frame:
            bells, self._bells_after_frame = self._bells_after_frame, []
            self._stamped.mark([callback for callback in bells if callback is not None], BEL * len(bells))

    def after_next_frame(self, callback: Stamped) -> None:
        """Call back once the next frame (composed after this call) is written and flushed."""
        self._frame_waiters.append(callback)

    def ring_bell(self, callback: Stamped | None = None, with_next_frame: bool = False) -> None:
        """Write a BEL now (or right after the next frame), flush it, and call back with the time it went out."""
        if with_next_frame and self._stamped is not None:
            self._bells_after_frame.append(callback)
            return
        if self._stamped is None:
            self.write(BEL)
        else:
            self._stamped.mark([callback] if callback is not None else [], BEL)

    def close(self) -> None:
        super().close()
        if self._stamped is not None:
            self._stamped.stop()
            self._stamped = None
        if self._switch_interval is not None:
            sys.setswitchinterval(self._switch_interval)
            self._switch_interval = None

    def _report(self, callbacks: list[Stamped], t: float) -> None:
        # On the output thread: the callbacks belong to the event loop.
        loop = self._stamp_loop
        if loop is None or not callbacks:
            return
        for callback in callbacks:
            try:
                loop.call_soon_threadsafe(callback, t)
            except RuntimeError:
                return  # the loop has closed: the app is gone
