"""`handover replay`: a session played back in the supervision view, from its events.

The app owns a replay clock: while playing, round time runs at `speed`
times the wall clock; an interval timer moves the view there (the robot's
moves, control, alarms, the trap, the cards and the counters come from
`core.study.replay.RoundReplay`). Seeking rebuilds the state from the
events, so a jump back shows exactly what was on the participant's screen
then. The view is read-only: no key reaches a round.

Keys: Space play/pause (at the end: from the start), n or . one event
(pauses), ← → 10 s back/forward, + - speed, ] [ next/previous round, q quit;
h shows the next heading's map when fewer than eight fit.

Tests pass ``autotick=False`` and a fake ``wall`` clock and call `tick()`,
so nothing waits on real time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Container
from textual.css.query import NoMatches
from textual.widgets import Header, Static

from core.errors import excerpt
from core.study.replay import RoundReplay, describe_event
from core.study.replay_log import SessionReplay

from .lifecycle import SignalExit
from .themes import ThemedApp
from .widgets.footer import SteadyFooter
from .widgets.status import clock_text
from .widgets.supervision import WIDGETS_TCSS, SupervisionView

SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
"""Playback speeds the + and - keys step through."""
TICK_HZ = 20.0
"""Replay clock updates per second while playing."""
SEEK_S = 10.0
"""Seconds the arrow keys jump."""


@dataclass(frozen=True)
class LayoutOnly:
    """What the supervision view needs of a policy when no confidence maps are shown: the maze."""

    layout: Any
    """The maze."""


def speed_text(speed: float) -> str:
    return f"{speed:g}x"


SEEK_KEYS = Binding.Group(f"±{SEEK_S:g}s", compact=True)
SPEED_KEYS = Binding.Group("speed", compact=True)
ROUND_KEYS = Binding.Group("round", compact=True)


class ReplayApp(SignalExit, ThemedApp, App[int]):
    """One session's rounds, played back."""

    CSS_PATH = [WIDGETS_TCSS, "replay.tcss"]
    TITLE = "handover replay"
    BINDINGS = [
        Binding("space", "play", "play/pause", key_display="␣", priority=True),
        Binding("n,full_stop", "step", "step", key_display="n", priority=True),
        Binding("left", "seek(-1)", "-10s", key_display="←", priority=True, group=SEEK_KEYS),
        Binding("right", "seek(1)", "+10s", key_display="→", priority=True, group=SEEK_KEYS),
        Binding("plus,equals_sign", "speed(1)", "faster", key_display="+", priority=True, group=SPEED_KEYS),
        Binding("minus", "speed(-1)", "slower", key_display="-", priority=True, group=SPEED_KEYS),
        Binding("left_square_bracket", "round(-1)", "prev round", key_display="[", priority=True, group=ROUND_KEYS),
        Binding("right_square_bracket", "round(1)", "next round", key_display="]", priority=True, group=ROUND_KEYS),
        Binding("q", "quit", "quit", priority=True),
    ]

    def __init__(
        self,
        session: SessionReplay,
        *,
        start: int = 0,
        speed: float = 1.0,
        policy: Any = None,
        policies: list[Any] | None = None,
        policy_note: str = "",
        play: bool = True,
        wall: Callable[[], float] = time.monotonic,
        autotick: bool = True,
        mono: bool = False,
        theme: str | None = None,
    ) -> None:
        super().__init__()
        self.setup_themes(theme)
        self.session = session
        self.position = int(start)
        """Which of `session.rounds` plays."""
        self.speed = float(speed)
        """Round seconds per wall-clock second."""
        self.policies = list(policies) if policies is not None else [policy] * len(session.rounds)
        """The policy of each round (None: shown without confidence maps)."""
        self.policy_note = policy_note
        """Why no confidence maps are shown ("" when they are)."""
        self.playing = bool(play)
        self.wall = wall
        self.autotick = autotick
        self.mono = bool(mono) or self.no_color
        self.replay: RoundReplay = session.replay(self.position)
        self.view: SupervisionView | None = None
        self._anchor_wall = wall()
        self._anchor_t = 0.0
        self.sub_title = self._sub_title()

    # -- composition ---------------------------------------------------------
    @property
    def policy(self) -> Any:
        """The policy of the round playing (its confidence maps), or None."""
        return self.policies[self.position]

    def compose(self) -> ComposeResult:
        yield Header()
        with Container(id="main"):
            self.view = self._make_view()
            yield self.view
        yield Static("", id="event-line", markup=False)
        yield SteadyFooter(compact=True)

    def _make_view(self) -> SupervisionView:
        policy = self.policy if self.policy is not None else LayoutOnly(self.session.layout)
        return SupervisionView(
            self.replay, policy, self.replay.cards, self.clock,
            metric=str(self.session.config.get("metric", "hucb")),
            fraction=float(self.session.config.get("handover_fraction", 0.15) or 0.15),
            mono=self.mono, show_heatmap=self.policy is not None, readonly=True, id="supervision",
        )

    def on_mount(self) -> None:
        self.hook_signals()
        self._show()
        if self.policy_note:
            self.notify(f"No confidence maps: {self.policy_note}.", title="replay", timeout=8)
        for note in self.session.notes:
            self.notify(note, title="replay", timeout=8)
        if self.autotick:
            self.set_interval(1.0 / TICK_HZ, self.tick)

    def on_unmount(self) -> None:
        self.unhook_signals()

    # -- the replay clock ---------------------------------------------------------
    def clock(self) -> float:
        """Round time now."""
        if not self.playing:
            return self.replay.t
        return self._anchor_t + (self.wall() - self._anchor_wall) * self.speed

    def _anchor(self) -> None:
        self._anchor_wall = self.wall()
        self._anchor_t = self.replay.t

    def tick(self) -> None:
        """Move the view to the replay clock (the interval timer calls it; tests call it)."""
        if not self.playing or self.view is None or not self.view.is_mounted:
            return
        if self.view.too_small:
            self._anchor()  # hidden behind "terminal too small": the replay waits
            return
        try:
            self.view.advance(self.clock())
            if self.replay.at_end:
                self.playing = False
            self._show()
        except NoMatches:
            pass  # the timer can fire while the app closes, after its widgets are gone

    def _show(self) -> None:
        """Status note, event line and footer after anything moved."""
        if self.view is None or not self.view.is_mounted:
            return
        r = self.replay
        state = "▶" if self.playing else "❚❚"
        self.view.note = f"{state} {speed_text(self.speed)}"
        self.view.sync()
        line = f"{r.timeline.label} · event {r.position}/{r.count}"
        if r.position:
            line += f" at {r.events[r.position - 1]['t']:.2f} s: {describe_event(r.snapshot.last)}"
        if r.at_end and not r.ended:
            line += " · the log ends here"
        self.query_one("#event-line", Static).update(line)
        self.refresh_bindings()

    def _sub_title(self) -> str:
        s = self.session
        return (f"{excerpt(s.participant, 40)}{' (pilot)' if s.pilot else ''} · {self.position + 1} of "
                f"{len(s.rounds)}: "
                f"{self.replay.timeline.label}")

    # -- actions ------------------------------------------------------------------
    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in ("quit", "play"):
            return True
        if self.view is None or self.view.too_small:
            return False
        if action == "step":
            return self.replay.position < self.replay.count
        if action == "speed":
            up = int(str(parameters[0])) > 0
            return self.speed < SPEEDS[-1] if up else self.speed > SPEEDS[0]
        if action == "round":
            target = self.position + int(str(parameters[0]))
            return 0 <= target < len(self.session.rounds)
        return True

    def action_play(self) -> None:
        if self.playing:
            self.playing = False
        else:
            if self.replay.at_end:
                self._move_to(0.0)
            self.playing = True
            self._anchor()
        self._show()

    def action_step(self) -> None:
        self.playing = False
        if self.view is not None:
            self.view.step()
        self._show()

    def action_seek(self, direction: int) -> None:
        t = self.clock() + int(direction) * SEEK_S
        self._move_to(t)
        self._anchor()
        if self.replay.at_end:
            self.playing = False
        self._show()

    def action_speed(self, direction: int) -> None:
        now = self.clock()
        if int(direction) > 0:
            faster = [s for s in SPEEDS if s > self.speed + 1e-9]
            self.speed = faster[0] if faster else self.speed
        else:
            slower = [s for s in SPEEDS if s < self.speed - 1e-9]
            self.speed = slower[-1] if slower else self.speed
        if self.playing:
            self._move_to(now)
            self._anchor()
        self._show()

    async def action_round(self, direction: int) -> None:
        target = self.position + int(direction)
        if not 0 <= target < len(self.session.rounds):
            return
        before = self.policy
        self.position = target
        self.replay.load(self.session.rounds[target])
        if self.policy is not before and self.view is not None:
            # Another policy (learned between rounds), or none: the maps are built for one policy.
            await self.view.remove()
            self.view = self._make_view()
            await self.query_one("#main", Container).mount(self.view)
        self._move_to(0.0)
        self._anchor()
        self.sub_title = self._sub_title()
        self._show()

    def _move_to(self, t: float) -> None:
        if self.view is None:
            return
        t = min(max(0.0, t), self.replay.end_t if math.isfinite(self.replay.end_t) else t)
        self.view.advance(t)
        self.view.board.sync()

    # -- for the command line ----------------------------------------------------------
    @property
    def clock_text(self) -> str:
        """The replay clock as the status bar shows it."""
        return clock_text(self.replay.t)
