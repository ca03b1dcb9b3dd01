"""A timed round of the study: the supervision view on the round clock.

The screen owns the clock and keeps the round on its own schedule: after
every move of the engine it sets one timer for the next instant anything is
due (a robot step, a reminder, a trap release, a card turning back, the next
second of the status clock, the end), with asyncio's `call_at` on the same
monotonic clock, so a timed event is processed as soon as the event loop is
free after it is due and never waits for a poll. The engine journals each
such event with `t` (when processed) and `t_due` (when scheduled).

Keys are stamped when their bytes arrived (`tui.terminal_timing`) and the
robot's reactions on screen and the alarm's bell with the moment the frame
or the BEL went out to the terminal (`t_shown`, `t_bell`); the stamps
are journaled as `event_times` entries as they come in. The round's t = 0
is anchored to the monotonic and the wall clock (`clock` in round_start).

Tests build the app with `autotick=False` and call `tick(t)` themselves, so
no test waits on the wall clock.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Static

from core.sim.trigger import DEFAULT_FRACTION
from core.study.clock import T_DIGITS, clock_anchor

from .. import terminal_timing
from ..widgets import SupervisionView
from ..widgets.footer import SteadyFooter

SHOWN_TYPES = frozenset({"round_start", "spawn", "robot_action", "human_action", "take_control", "return_control",
                         "alarm", "resume", "target_found", "trap"})
"""Robot events whose frame is stamped (`t_shown`): what the participant sees of the robot."""

CONDITION_HINT = {
    "robot": "robot-initiated: when the robot stops and alarms, give it ONE action (←/→/↑)",
    "human": "human-initiated: Space takes control, ←/→/↑ drive, Space hands it back",
}


@dataclass(frozen=True)
class RoundResult:
    """What a finished round hands back to the study flow."""

    stats: Any
    """The engine's RoundStats."""
    matches: int
    """Card pairs matched in the round."""
    duration_s: float
    """Round time when it ended."""
    reason: str
    """`time` (clock ran out) or `stopped` (practice ended by a key)."""


class RoundScreen(Screen[RoundResult]):
    """Runs one round; dismisses with a RoundResult when the engine finishes."""

    BINDINGS = [Binding("ctrl+q", "app.quit_study", "Quit", show=False, priority=True)]

    def __init__(
        self,
        engine: Any,
        cards: Any,
        policy: Any,
        *,
        title: str,
        condition: str,
        clock: Callable[[], float],
        autotick: bool = True,
        metric: str = "hucb",
        fraction: float = DEFAULT_FRACTION,
        show_heatmap: bool = True,
        mono: bool = False,
        collector: Any = None,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.engine = engine
        self.cards = cards
        self.policy = policy
        self.title_text = title
        self.condition = condition
        self.clock = clock
        self.autotick = autotick
        self.metric = metric
        self.fraction = fraction
        self.show_heatmap = show_heatmap
        self.mono = mono
        self.collector = collector
        """A `core.study.collector.CollectorHold` held while the round runs (None: the collector as it is)."""
        self._t0: float | None = None
        self._due: asyncio.TimerHandle | None = None
        self._done = False
        self._held_at: float | None = None
        """Round time frozen while the terminal is too small to show the round."""
        self._stamps_keys = terminal_timing.stamps_keys(clock)
        self._banner_shown: tuple[str, bool] | None = None
        self._in_tick = False
        self._drawn = False
        """The round's first frame has been written: a bell now rings at once, not with that frame."""
        self.holds = 0
        """Times the round clock was held because the terminal got too small."""
        self.alarms_seen = 0
        """Alarm rings this screen passed to the app (tests check it)."""

    def compose(self) -> ComposeResult:
        self._banner_shown = (self._banner_text(), False)
        yield Static(self._banner_shown[0], id="round-banner")
        yield self._make_view()
        yield SteadyFooter(compact=True)

    def _make_view(self) -> SupervisionView:
        view = SupervisionView(
            self.engine,
            self.policy,
            self.cards,
            clock=self.now,
            metric=self.metric,
            fraction=self.fraction,
            mono=self.mono,
            show_heatmap=self.show_heatmap,
            id="supervision",
        )
        view.stamp = self.stamp
        view.on_events = self._on_events
        view.expected_size = self._view_size
        return view

    def _view_size(self) -> tuple[int, int]:
        """The view's size once laid out: the screen less the banner (as it wraps) and the footer, as their
        styles size them."""
        width, height = self.app.size
        banner = self.query_one("#round-banner", Static).styles
        text = Text.from_markup(self._banner_text()).cell_len
        lines = max(1, -(-text // max(1, width - banner.gutter.width)))
        if banner.max_height is not None:
            lines = min(lines, int(banner.max_height.value))
        footer = self.query_one(SteadyFooter).styles.height
        return width, height - lines - (int(footer.value) if footer is not None else 1)

    @property
    def view(self) -> SupervisionView:
        return self.query_one(SupervisionView)

    def _banner_text(self) -> str:
        hint = CONDITION_HINT.get(self.condition, self.condition)
        if getattr(self, "_held_at", None) is not None:
            return f"[b]{self.title_text}[/b] · paused: the terminal is too small; enlarge it to go on"
        if self.engine.started and self.engine.alarm_active:
            return f"[b reverse] ALARM [/] {self.title_text}: the robot needs one action from you (←/→/↑)"
        return f"[b]{self.title_text}[/b] · {hint}"

    def on_mount(self) -> None:
        if self.collector is not None:
            self.collector.begin()  # before t = 0: its last quick collection is not part of the round
        anchor = self._set_origin(0.0)
        if self.autotick:
            self.engine.clock = self.now
            self.cards.clock = self.now
        out = self.engine.start(0.0, **({"clock": anchor} if anchor else {}))
        view = self.view
        view.sync()
        view.focus()
        # Until the round's first frame is out, an alarm (one raised at the spawn) is not on the screen yet:
        # its bell rings with that frame, so that what is heard and what is seen start together.
        if not terminal_timing.after_next_frame(self.app, self._first_frame_written):
            self._drawn = True
        self._on_events(out, True)

    def _set_origin(self, t: float) -> dict[str, int] | None:
        """Round time t is now: set the origin; on the monotonic clock, return the clock anchor of t = 0."""
        if self.clock is time.monotonic:
            anchor = clock_anchor()
            self._t0 = anchor["monotonic_ns"] / 1e9 - t
            shift = round(t * 1e9)
            return {"monotonic_ns": anchor["monotonic_ns"] - shift, "wall_ns": anchor["wall_ns"] - shift}
        self._t0 = self.clock() - t
        return None

    def now(self) -> float:
        """Round time from the app's clock."""
        if self._t0 is None:
            return 0.0
        if self._held_at is not None:
            return self._held_at
        return max(0.0, self.clock() - self._t0)

    def stamp(self, message: Message) -> float:
        """Round time of a key or click: when its bytes arrived, or (a headless test clock) when handled."""
        if self._held_at is not None or self._t0 is None or not self._stamps_keys:
            return self.now()
        # A key read before the round began (typed ahead on the screen before) counts at t = 0.
        return max(0.0, terminal_timing.key_stamp(message) - self._t0)

    def tick(self, t: float | None = None) -> None:
        """Move the round clock to t (default: now) and redraw; ends the round when due.

        While the terminal is too small to show the round ("terminal too
        small"), the round clock stands still: the participant cannot see
        the robot, the alarms or the cards, so the round must not run on.
        """
        if self._done:
            return
        self._hold_while_hidden()
        self._in_tick = True
        try:
            self.view.advance(self.now() if t is None else float(t))
        finally:
            self._in_tick = False
        self._refresh_banner()
        if self.engine.finished:
            self._finish(self.engine.t, "time")
        else:
            self._schedule()

    # ---- the round's own schedule -------------------------------------------

    def _next_due(self) -> float:
        due = [t for t in (self.engine.next_due_t, self.cards.next_due_t) if t is not None]
        due.append(float(int(self.now()) + 1))  # the status clock's next second
        return min(due)

    def _schedule(self) -> None:
        """One timer at the next instant anything is due (none while held, in tests, or once done)."""
        if self._due is not None:
            self._due.cancel()
            self._due = None
        if not self.autotick or self._done or self._held_at is not None or self._t0 is None:
            return
        when = self._next_due()
        loop = asyncio.get_running_loop()
        # The loop's clock is time.monotonic; a test clock only gets the delay.
        delay = max(0.0, when - self.now())
        self._due = loop.call_later(delay, self._on_due)

    def _on_due(self) -> None:
        self._due = None
        try:
            self.tick()
        except Exception as exc:  # outside a message handler: hand it to Textual's own error handling
            self.app.call_later(_reraise, exc)

    # ---- stamps ----------------------------------------------------------------

    def _on_events(self, out: list[dict], changed: bool) -> None:
        """Engine events just emitted: ring their alarms now, stamp the frame that shows them."""
        for event in out:
            if event.get("type") == "alarm":
                self._ring(event)
        shown = [e for e in out if e.get("type") in SHOWN_TYPES]
        if changed and shown:
            terminal_timing.after_next_frame(self.app, lambda t: self._stamped(shown, "t_shown", t))
        if not self._in_tick and not self._done and self._t0 is not None:
            self._schedule()  # a key may have moved what is due next (a trap, an answered alarm)

    def _ring(self, event: dict) -> None:
        self.alarms_seen += 1
        beeps = int(event.get("beeps", 0))

        def written(t: float) -> None:
            self._stamped([event], "t_bell", t)
            note = getattr(self.engine, "note_bell", None)
            if note is not None and not event.get("repeat"):
                note(self._round_t(t), event)

        alarm = getattr(self.app, "alarm", None)
        if alarm is not None:
            alarm(beeps, on_bell=written, with_next_frame=not self._drawn)
        elif beeps > 0:
            terminal_timing.ring_bell(self.app, written, with_next_frame=not self._drawn)

    def _first_frame_written(self, stamp: float) -> None:
        self._drawn = True

    def _round_t(self, stamp: float) -> float:
        return round((stamp - self._t0) if self._t0 is not None else 0.0, T_DIGITS)

    def _stamped(self, events: list[dict], field: str, stamp: float) -> None:
        """A frame or a bell went out at `stamp` (EVENT_CLOCK): journal it on each event."""
        if self._t0 is None or not self._stamps_keys:
            return  # a test clock: terminal stamps are on another clock
        t = self._round_t(stamp)
        fresh = [event for event in events if field not in event]
        for event in fresh:
            event[field] = t
        session = getattr(self.app, "session", None)
        times = getattr(session, "event_times", None)
        if times is not None and fresh:
            try:
                times(fresh, **{field: t})
            except RuntimeError:  # the log is closed (quitting) or the round is over
                pass

    # ---- holds -----------------------------------------------------------------

    def _hold_while_hidden(self) -> None:
        hidden = self.view.too_small
        if hidden and self._held_at is None and self._t0 is not None:
            self._held_at = max(0.0, self.clock() - self._t0)
            self.holds += 1
            self._journal("round_hold", t=round(self._held_at, T_DIGITS), reason="terminal too small")
        elif not hidden and self._held_at is not None:
            held, self._held_at = self._held_at, None
            anchor = self._set_origin(held)
            self._journal("round_hold_end", t=round(held, T_DIGITS), **({"clock": anchor} if anchor else {}))
            self._schedule()

    def _journal(self, kind: str, **fields: Any) -> None:
        session = getattr(self.app, "session", None)
        note = getattr(session, "note", None)
        if note is not None:
            try:
                note(kind, **fields)
            except RuntimeError:  # a log already closed (quitting) must not break the screen
                pass

    def _refresh_banner(self) -> None:
        shown = (self._banner_text(), bool(self.engine.alarm_active))
        if shown == self._banner_shown:
            return  # unchanged: no redraw
        self._banner_shown = shown
        banner = self.query_one("#round-banner", Static)
        banner.update(shown[0])
        banner.set_class(shown[1], "-alarm")

    @on(SupervisionView.SizeChecked)
    def _size_checked(self) -> None:
        if not self._done:
            self._hold_while_hidden()
            self._refresh_banner()
            if self._held_at is not None:
                self._schedule()  # cancels the timer: the clock stands still

    @on(SupervisionView.AlarmRaised)
    def _alarm(self, message: SupervisionView.AlarmRaised) -> None:
        self._refresh_banner()

    @on(SupervisionView.HumanInput)
    def _human(self) -> None:
        self._refresh_banner()
        if self.engine.finished:
            self._finish(self.engine.t, "time")

    @on(SupervisionView.RoundFinished)
    def _finished(self) -> None:
        self._finish(self.engine.t, "time")

    def _finish(self, t: float, reason: str) -> None:
        if self._done:
            return
        self._done = True
        self._schedule()  # cancels the timer
        self.dismiss(RoundResult(self.engine.stats, int(self.cards.matches), float(t), reason))

    def on_unmount(self) -> None:
        self.halt()

    def halt(self) -> None:
        """Nothing more is due: the app is leaving and its log is about to close (a step due in between would
        journal to a closed log)."""
        self._done = True
        if self._due is not None:
            self._due.cancel()
            self._due = None


def _reraise(exc: Exception) -> None:
    raise exc
