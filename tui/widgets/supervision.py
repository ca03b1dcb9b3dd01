"""The supervision screen body: maze, confidence maps and cards, plus the status line.

Given an engine, a `Policy` and a `CardGame`, this widget draws them and
routes the keys; the demo app, the study's round screen (and any replay or
live view) use it. It does not own a timer: its screen moves the clock
(`advance(t)` or `step()`) and gives it `clock()` for the round time. A key
is stamped with `stamp(message)` (the screen's: when the key's bytes
arrived, `tui.terminal_timing`; by default the clock when handled), and the
robot keys are handled from the key event itself, so each carries its own
stamp to the engine however many keys wait behind it.

The engine and the cards are what `core.study.view.RoundView` and `CardsView`
say: the live round (`RoundEngine` and `CardGame`) or a replay (`RoundReplay`
and its cards). Space works where the controller hands control over on it; a
controller with `retune(metric=, fraction=, policy=)` follows the metric and
share shown. A read-only view (a replay) can set `readonly=True`: then no key
reaches the engine and no click turns a card.

Layout: on every resize `tui.widgets.sizing.plan` picks the arrangement of
the three panels, the cell scale of the maze and the maps, how many maps show
at once (8, 4 or 1) and the card size, for any area from 80x24 up; a maze
too big even then is shown through a window that follows the robot. Only an
area too small for a window of a few cells says "terminal too small".

Key split (robot keys never flip a card, card keys never move the robot):
robot: Space (take / return control), ←/l (L), →/r (R), ↑/f (F);
cards: mouse click, or w/a/s/d to move the cursor and Enter to flip;
maps: h shows the next heading when fewer than eight maps fit (pins it; after
NW it follows the robot again).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from textual import events, on
from textual.actions import parse as parse_action
from textual.app import ComposeResult
from textual.binding import Binding
from textual.message import Message
from textual.widget import Widget

from core.sim.trigger import DEFAULT_FRACTION
from core.study.round import RoundStats
from core.study.view import CardsView, RoundView

from .cards import CardBoard
from .grid import GridView
from .heatmap import N_MAPS, HeatmapView
from .line_styles import Panel, Panels, StillLines
from .sizing import Plan, minimum_size, plan
from .status import StatusBar, StatusInfo
from .too_small import TooSmall

WIDGETS_TCSS = Path(__file__).with_name("widgets.tcss")
"""Stylesheet of these widgets: add it to the CSS_PATH of any app or screen using them, and mix
`tui.themes.ThemedApp` into that app (its theme variables give the colours)."""

ACTION_INDEX = {"L": 0, "R": 1, "F": 2}
STATUS_LINES = 1
STAMPED_ACTIONS = frozenset({"hand_over", "robot", "card_flip"})
"""Actions run from the key event itself, with the key's stamp (the robot keys and the card flip)."""


ROBOT_KEYS = Binding.Group("act", compact=True)
CARD_KEYS = Binding.Group("cards", compact=True)


class SupervisionView(StillLines, Widget, can_focus=True):
    """Robot grid, confidence heatmaps, card board and status bar."""

    BINDINGS = [
        Binding("space", "hand_over", "control", key_display="␣"),
        Binding("left,l", "robot('L')", "L", key_display="←", group=ROBOT_KEYS),
        Binding("up,f", "robot('F')", "F", key_display="↑", group=ROBOT_KEYS),
        Binding("right,r", "robot('R')", "R", key_display="→", group=ROBOT_KEYS),
        Binding("w", "card_cursor(-1, 0)", "cards", key_display="wasd", group=CARD_KEYS),
        Binding("a", "card_cursor(0, -1)", "card left", show=False),
        Binding("s", "card_cursor(1, 0)", "card down", show=False),
        Binding("d", "card_cursor(0, 1)", "card right", show=False),
        Binding("enter", "card_flip", "flip card", key_display="⏎", group=CARD_KEYS),
        # Shown where it acts, in the title of the map panel ("h: pin"), not in the footer.
        Binding("h", "cycle_heading", "heading", show=False),
    ]

    @classmethod
    def stamped_keys(cls) -> dict[str, tuple[str, tuple[Any, ...]]]:
        """Key -> (action, parameters) of the bindings run with the key's stamp (read from BINDINGS)."""
        out: dict[str, tuple[str, tuple[Any, ...]]] = {}
        for binding in cls.BINDINGS:
            if not isinstance(binding, Binding):
                continue
            _, name, params = parse_action(binding.action)
            if name in STAMPED_ACTIONS:
                for key in binding.key.split(","):
                    out[key.strip()] = (name, params)
        return out

    @dataclass
    class AlarmRaised(Message):
        """The robot asks for help: the app rings the bell `beeps` times."""

        beeps: int
        """Bells to ring."""

    @dataclass
    class RoundFinished(Message):
        """The engine's round ended (time is up, or `finish()`)."""

        stats: RoundStats
        """The engine's counters."""

    @dataclass
    class HumanInput(Message):
        """A robot key or Space was handled (the screen may log or react)."""

        key: str
        """'space', 'L', 'R' or 'F'."""
        events: list[dict]
        """Engine events it caused."""

    @dataclass
    class SizeChecked(Message):
        """The view became too small to show the panels, or big enough again."""

        too_small: bool
        """True while "terminal too small" is shown instead of the panels."""

    def __init__(
        self,
        engine: RoundView,
        policy: Any,
        cards: CardsView,
        clock: Callable[[], float],
        metric: str = "hucb",
        fraction: float = DEFAULT_FRACTION,
        mono: bool = False,
        show_heatmap: bool = True,
        readonly: bool = False,
        *,
        name: str | None = None,
        id: str | None = None,
        classes: str | None = None,
    ) -> None:
        super().__init__(name=name, id=id, classes=classes)
        self.engine = engine
        self.policy = policy
        self.cards = cards
        self.clock = clock
        self.metric = metric
        self.fraction = float(fraction)
        self.mono = mono
        self.show_heatmap = show_heatmap
        self.paused = False
        """Shown in the status bar; the screen owning the clock decides what it means."""
        self.note = ""
        """Extra status-bar text."""
        self.readonly = readonly
        """No key reaches the engine (a replay)."""
        self._finished_posted = False
        self.layout_plan: Plan | None = None
        """The layout in force (None before the first resize)."""
        self.stamp: Callable[[Message], float] = lambda message: self.clock()
        """Round time of a key or click (the screen's; by default the clock when it is handled)."""
        self.on_events: Callable[[list[dict], bool], None] | None = None
        """Called at once with the engine events of every clock move or key, and whether the robot's picture
        changed (the screen stamps their frame and rings the bell)."""
        self._keys = self.stamped_keys()
        engine.on_alarm = self._on_alarm
        self.expected_size: Callable[[], tuple[int, int]] | None = None
        """The screen's guess of this view's size before the first layout (width, height); None: no guess."""

    def compose(self) -> ComposeResult:
        yield TooSmall(id="too-small")
        with Panels(id="panels"):
            with Panel(id="grid-panel", classes="panel") as panel:
                panel.border_title = "robot"
                yield GridView(self.policy.layout, self.engine.env, mono=self.mono, id="grid")
            if self.show_heatmap:
                with Panel(id="heat-panel", classes="panel") as panel:
                    panel.border_title = "confidence by heading"
                    yield HeatmapView(self.policy, self.metric, self.fraction, mono=self.mono, id="heatmap")
            with Panel(id="card-panel", classes="panel") as panel:
                panel.border_title = "cards"
                yield CardBoard(self.cards, self.clock, interactive=not self.readonly, id="cards",
                                stamp=lambda message: self.stamp(message))
        yield StatusBar(id="status")

    def on_mount(self) -> None:
        self.sync()
        if self.expected_size is not None:
            # Arranged for the size it will most likely get, before the first layout: otherwise the first
            # resize changes the arrangement and everything is laid out and drawn again at once.
            p = self.plan_for(*self.expected_size())
            if p.fits:
                self._apply_plan(p)
        self._check_size()

    # -- parts --------------------------------------------------------------
    @property
    def grid(self) -> GridView:
        return self.query_one(GridView)

    @property
    def heatmap(self) -> HeatmapView | None:
        found = self.query(HeatmapView)
        return found.first() if found else None

    @property
    def board(self) -> CardBoard:
        return self.query_one(CardBoard)

    @property
    def status(self) -> StatusBar:
        return self.query_one(StatusBar)

    # -- size ---------------------------------------------------------------
    def plan_for(self, width: int, height: int) -> Plan:
        """The layout for a view of width x height cells (the status line included)."""
        layout = self.policy.layout
        return plan(int(width), int(height) - STATUS_LINES, (layout.rows, layout.cols),
                    (self.cards.rows, self.cards.cols), show_heatmap=self.show_heatmap, headings=layout.headings)

    def fits(self, width: int, height: int) -> bool:
        """True if some layout fits a view of width x height."""
        return self.plan_for(width, height).fits

    def min_terminal_size(self) -> tuple[int, int]:
        """About the smallest terminal that shows the panels, counting what the screen adds around this view."""
        layout = self.policy.layout
        w, h = minimum_size((layout.rows, layout.cols), (self.cards.rows, self.cards.cols),
                            show_heatmap=self.show_heatmap)
        app_w, app_h = self.app.size
        extra_w = max(0, app_w - self.size.width) if self.size.width else 0
        extra_h = max(0, app_h - self.size.height) if self.size.height else 0
        return w + extra_w, h + STATUS_LINES + extra_h

    def min_terminal_sizes(self) -> list[tuple[int, int]]:
        return [self.min_terminal_size()]

    @property
    def too_small(self) -> bool:
        return self.has_class("-too-small")

    @property
    def heading_keys(self) -> bool:
        """True when fewer maps show than the world has headings (the `h` key picks the heading)."""
        heat = self.heatmap
        return heat is not None and heat.maps < len(heat.world_headings)

    def on_resize(self) -> None:
        self._check_size()

    def _check_size(self) -> None:
        w, h = self.size
        if not (w and h):
            return
        p = self.plan_for(w, h)
        small = not p.fits
        if small:
            aw, ah = self.app.size
            nw, nh = self.min_terminal_size()
            self.query_one("#too-small", TooSmall).show_sizes((nw, nh), (aw, ah))
        else:
            self._apply_plan(p)
        changed = small != self.has_class("-too-small")
        self.set_class(small, "-too-small")
        if changed:
            self.refresh_bindings()
            self.post_message(self.SizeChecked(small))

    def _apply_plan(self, p: Plan) -> None:
        before = self.heading_keys
        self.layout_plan = p
        # The classes set together, the view restyled once: each class changed on its own restyles every
        # widget of the view.
        wanted = {f"-{name}": p.arrangement == name for name in ("row", "left", "top")}
        wanted["-tight"] = p.padding == 0
        changed = False
        for name, add in wanted.items():
            if self.has_class(name) != add:
                self.set_class(add, name, update=False)
                changed = True
        if changed:
            self.update_node_styles()
        self.grid.configure(p.grid_scale, p.window)
        heat = self.heatmap
        if heat is not None:
            heat.configure(p.heat_scale, p.maps, p.per_row, p.window)
        self.board.configure(p.card)
        self._place_panels(p)
        if before != self.heading_keys:
            self.refresh_bindings()

    def _place_panels(self, p: Plan) -> None:
        """Place the panels on #panels' grid: widths and heights from the plan, the rest to the maps."""
        panels = self.query_one("#panels")
        chrome = 2 + 2 * p.padding
        gw, gh = p.grid[0] + chrome, p.grid[1] + 2
        cw, ch = p.cards[0] + chrome, p.cards[1] + 2
        styles = panels.styles
        heat_panels = self.query("#heat-panel")
        card_panel = self.query_one("#card-panel")
        if not heat_panels:
            styles.grid_size_columns, styles.grid_size_rows = 2, 1
            styles.grid_columns, styles.grid_rows = f"{gw} 1fr", "1fr"
            return
        heat_panel = heat_panels.first()
        if p.arrangement == "top":
            if panels.children.index(card_panel) > panels.children.index(heat_panel):
                panels.move_child(card_panel, before=heat_panel)
        elif panels.children.index(card_panel) < panels.children.index(heat_panel):
            panels.move_child(card_panel, after=heat_panel)
        if p.arrangement == "row":
            styles.grid_size_columns, styles.grid_size_rows = 3, 1
            styles.grid_columns, styles.grid_rows = f"{gw} 1fr {cw}", "1fr"
            heat_panel.styles.row_span, heat_panel.styles.column_span = 1, 1
        elif p.arrangement == "left":
            styles.grid_size_columns, styles.grid_size_rows = 2, 2
            styles.grid_columns, styles.grid_rows = f"{max(gw, cw)} 1fr", f"{gh} 1fr"
            heat_panel.styles.row_span, heat_panel.styles.column_span = 2, 1
        else:
            styles.grid_size_columns, styles.grid_size_rows = 2, 2
            styles.grid_columns, styles.grid_rows = f"{gw} 1fr", f"{max(gh, ch)} 1fr"
            heat_panel.styles.row_span, heat_panel.styles.column_span = 1, 2

    # -- clock --------------------------------------------------------------
    def advance(self, t: float) -> list[dict]:
        """Move the round clock to t (robot ticks, card flip-backs) and redraw."""
        out = self.engine.advance(t)
        self.board.advance(t)
        self._report(out, self.sync())
        return out

    def step(self) -> list[dict]:
        """Exactly one robot tick, then redraw."""
        out = self.engine.step()
        self.board.advance(self.engine.t)
        self._report(out, self.sync())
        return out

    def _report(self, out: list[dict], changed: bool) -> None:
        if self.on_events is not None and out:
            self.on_events(out, changed)

    def sync(self) -> bool:
        """Push the engine's state into the widgets (attributes down); True if the robot or the status line changed.

        Everything changes in the same frame: Textual re-renders every visible
        widget (from its line cache) once per frame, so one frame per robot
        step is cheaper than several small ones.
        """
        e = self.engine
        grid = self.grid
        before = (grid.pose, grid.in_control, grid.alarm, grid.stuck)
        if e.state >= 0:
            row, col, heading = e.pose
            grid.pose = (int(row), int(col), int(heading))
        grid.in_control = e.in_control
        grid.alarm = bool(e.alarm_active)
        grid.stuck = bool(e.stuck)
        changed = before != (grid.pose, grid.in_control, grid.alarm, grid.stuck) and not self.too_small
        heat = self.heatmap
        if heat is not None:
            heat.robot_state = int(e.state) if e.state >= 0 else None
        s = e.stats
        shown_before = self.status.info.text()
        self.status.info = StatusInfo(
            elapsed_s=e.t,
            remaining_s=e.remaining_s,
            targets=s.targets_found,
            matches=self.cards.matches,
            handovers=s.handovers,
            alarms=s.alarms,
            paused=self.paused,
            note=self.note,
        )
        changed = changed or (self.status.info.text() != shown_before and not self.too_small)
        if e.finished and not self._finished_posted:
            self._finished_posted = True
            self.post_message(self.RoundFinished(s))
        return changed

    # -- live tuning --------------------------------------------------------
    def set_metric(self, metric: str) -> None:
        """Show and trigger on another metric."""
        self.metric = metric
        self._retune()

    def set_fraction(self, fraction: float) -> None:
        """Flag another share of states (heatmap and, for `robot`, the trigger)."""
        self.fraction = float(fraction)
        self._retune()

    def set_policy(self, policy: Any) -> None:
        """Show and trigger on another policy of the same maze (one updated live); the engine keeps its own actions."""
        self.policy = policy
        heat = self.heatmap
        if heat is not None:
            heat.set_policy(policy)
        self._retune()

    def _retune(self) -> None:
        heat = self.heatmap
        if heat is not None:
            heat.metric = self.metric
            heat.fraction = self.fraction
        retune = getattr(self.engine.controller, "retune", None)  # the robot-initiated controller's
        if retune is not None:
            retune(metric=self.metric, fraction=self.fraction, policy=self.policy)
        self.sync()

    # -- input --------------------------------------------------------------
    def _on_alarm(self, beeps: int) -> None:
        self.post_message(self.AlarmRaised(int(beeps)))

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        # Nothing acts unseen while "terminal too small" replaces the panels.
        if self.too_small:
            return False
        if action == "cycle_heading":
            return self.heading_keys
        if self.readonly:
            return False
        # Space only where the controller hands control over on it (human-initiated).
        if action == "hand_over":
            controller = self.engine.controller
            return controller is not None and controller.uses_toggle
        return True

    def on_key(self, event: events.Key) -> None:
        # The binding would run the action only after the key has travelled up to the app, when later keys
        # may have been read already: run it here, with this key's own stamp.
        found = self._keys.get(event.key)
        if found is None:
            return
        name, params = found
        if self.check_action(name, params) is False:
            return
        event.stop()
        event.prevent_default()
        t = self.stamp(event)
        if name == "hand_over":
            self.action_hand_over(t)
        elif name == "robot":
            self.action_robot(str(params[0]), t)
        else:
            self.action_card_flip(t)

    def action_hand_over(self, t: float | None = None) -> None:
        """Space: take control from the robot or give it back (a human-initiated controller only)."""
        out = self.engine.human_toggle(self.clock() if t is None else t)
        self._report(out, self.sync())
        self.post_message(self.HumanInput("space", out))

    def action_robot(self, letter: str, t: float | None = None) -> None:
        out = self.engine.human_action(ACTION_INDEX[letter], self.clock() if t is None else t)
        self._report(out, self.sync())
        self.post_message(self.HumanInput(letter, out))

    def action_card_cursor(self, drow: int, dcol: int) -> None:
        self.board.move_cursor(drow, dcol)

    def action_card_flip(self, t: float | None = None) -> None:
        self.board.flip_cursor(t)

    def action_cycle_heading(self) -> None:
        """Pin the next heading's map; after the last one, follow the robot again."""
        heat = self.heatmap
        if heat is None:
            return
        turn = N_MAPS // len(heat.world_headings)
        if heat.pinned is None:
            pose = self.engine.pose if self.engine.state >= 0 else (0, 0, 0)
            heat.pinned = (int(pose[2]) + turn) % N_MAPS
        elif (heat.pinned + turn) % N_MAPS == self._robot_heading():
            heat.pinned = None
        else:
            heat.pinned = (heat.pinned + turn) % N_MAPS

    def _robot_heading(self) -> int:
        return int(self.engine.pose[2]) if self.engine.state >= 0 else 0

    @on(CardBoard.Flipped)
    def _card_flipped(self) -> None:
        self.sync()
