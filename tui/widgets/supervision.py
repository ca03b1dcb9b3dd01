"""The supervision screen body: grid, heatmaps and cards side by side, plus status.

Given a `RoundEngine`, a `Policy` and a `CardGame`, this widget draws them and
routes the keys; the demo app and the study's round screen both use it. It
does not own a timer: its screen moves the clock (`advance(t)` or `step()`)
and gives it `clock()` for the time of key presses and clicks.

Key split (robot keys never flip a card, card keys never move the robot):
robot: Space (take / return control), ←/l (L), →/r (R), ↑/f (F);
cards: mouse click, or w/a/s/d to move the cursor and Enter to flip.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Static

from .cards import CardBoard
from .grid import HEADER_MIN_WIDTH, GridView
from .heatmap import HeatmapView
from .status import StatusBar, StatusInfo
from core.sim.trigger import DEFAULT_FRACTION

WIDGETS_TCSS = Path(__file__).with_name("widgets.tcss")
"""Stylesheet of these widgets: add it to the CSS_PATH of any app or screen using them."""

ACTION_INDEX = {"L": 0, "R": 1, "F": 2}
PANEL_CHROME = 4
"""Columns a panel adds around its widget: round border and 1-cell padding each side."""


class SupervisionView(Widget, can_focus=True):
    """Robot grid, confidence heatmaps, card board and status bar."""

    BINDINGS = [
        Binding("space", "toggle", "take/return control"),
        Binding("left,l", "robot('L')", "L", key_display="←/l"),
        Binding("right,r", "robot('R')", "R", key_display="→/r"),
        Binding("up,f", "robot('F')", "F", key_display="↑/f"),
        Binding("w", "card_cursor(-1, 0)", "cards", key_display="wasd"),
        Binding("a", "card_cursor(0, -1)", "card left", show=False),
        Binding("s", "card_cursor(1, 0)", "card down", show=False),
        Binding("d", "card_cursor(0, 1)", "card right", show=False),
        Binding("enter", "card_flip", "flip card", key_display="⏎"),
    ]

    @dataclass
    class AlarmRaised(Message):
        """The robot asks for help: the app rings the bell `beeps` times."""

        beeps: int
        """Bells to ring."""

    @dataclass
    class RoundFinished(Message):
        """The engine's round ended (time is up, or `finish()`)."""

        stats: Any
        """The engine's RoundStats."""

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
        engine: Any,
        policy: Any,
        cards: Any,
        clock: Callable[[], float],
        metric: str = "hucb",
        fraction: float = DEFAULT_FRACTION,
        mono: bool = False,
        show_heatmap: bool = True,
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
        self._finished_posted = False
        engine.on_alarm = self._on_alarm

    def compose(self) -> ComposeResult:
        yield Static("", id="too-small")
        with Horizontal(id="panels"):
            with Vertical(id="grid-panel", classes="panel") as panel:
                panel.border_title = "robot"
                yield GridView(self.policy.layout, self.engine.env, mono=self.mono, id="grid")
            if self.show_heatmap:
                with Vertical(id="heat-panel", classes="panel") as panel:
                    panel.border_title = "confidence by heading"
                    yield HeatmapView(self.policy, self.metric, self.fraction, mono=self.mono, id="heatmap")
            with Vertical(id="card-panel", classes="panel") as panel:
                panel.border_title = "cards"
                yield CardBoard(self.cards, self.clock, id="cards")
        yield StatusBar(id="status")

    def on_mount(self) -> None:
        self.sync()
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
    HEATMAPS_PER_ROW = (8, 4, 2, 1)
    """Side-by-side heatmap counts the heatmap widget may pick (the most that fit its width)."""

    def needed_size(self, grid_cell: int = 2, per_row: int = 2) -> tuple[int, int]:
        """(width, height) this view needs: grid cells `grid_cell` wide, `per_row` heatmaps side by side."""
        layout = self.policy.layout
        grid_w, grid_h = max(layout.cols * grid_cell + 2, HEADER_MIN_WIDTH), layout.rows + 4
        card_w, card_h = self.board.size_needed if self.is_mounted else (23, 12)
        width = grid_w + card_w + 2 * PANEL_CHROME
        height = max(grid_h, card_h)
        if self.show_heatmap:
            blocks = -(-8 // per_row)
            width += per_row * layout.cols * 2 + per_row - 1 + PANEL_CHROME
            height = max(height, blocks * (layout.rows + 1) + 3)
        return width, height + 2 + 1  # panel borders, status bar

    def arrangements(self, grid_cell: int = 2) -> list[tuple[int, int]]:
        """The sizes that fit the view, one per heatmap row width; none needs more of both than another.

        A wide maze fits short and wide terminals with two maps a row, or narrow
        and tall ones with one; a tall narrow maze fits with eight a row.
        """
        sizes = sorted({self.needed_size(grid_cell, n) for n in (self.HEATMAPS_PER_ROW if self.show_heatmap else (2,))})
        return [a for a in sizes if not any(b != a and b[0] <= a[0] and b[1] <= a[1] for b in sizes)]

    def fits(self, width: int, height: int, grid_cell: int = 2) -> bool:
        """True if some arrangement fits (the heatmaps then pick at least that many a row)."""
        return any(width >= w and height >= h for w, h in self.arrangements(grid_cell))

    def min_terminal_size(self) -> tuple[int, int]:
        """The smallest-area terminal size that fits, counting what the screen adds around this view."""
        return min(self.min_terminal_sizes(), key=lambda wh: wh[0] * wh[1])

    def min_terminal_sizes(self) -> list[tuple[int, int]]:
        """Every terminal size of `arrangements`, counting what the screen adds around this view."""
        app_w, app_h = self.app.size
        extra_w = max(0, app_w - self.size.width) if self.size.width else 0
        extra_h = max(0, app_h - self.size.height) if self.size.height else 0
        return [(w + extra_w, h + extra_h) for w, h in self.arrangements()]

    @property
    def too_small(self) -> bool:
        return self.has_class("-too-small")

    def on_resize(self) -> None:
        self._check_size()

    def _check_size(self) -> None:
        w, h = self.size
        # Wide maze cells where they still leave the heatmaps and cards room.
        self.grid.preferred_cell_width = 3 if self.fits(w, h, 3) else 2
        small = not self.fits(w, h)
        if small:
            aw, ah = self.app.size
            # The size needing the least enlargement of this terminal first, one alternative after it.
            sizes = sorted(self.min_terminal_sizes(), key=lambda wh: max(wh[0], aw) * max(wh[1], ah))
            need = f"{sizes[0][0]}x{sizes[0][1]}" + (f" (or {sizes[1][0]}x{sizes[1][1]})" if len(sizes) > 1 else "")
            self.query_one("#too-small", Static).update(f"terminal too small: need at least {need}, have {aw}x{ah}")
        changed = small != self.has_class("-too-small")
        self.set_class(small, "-too-small")
        if changed:
            self.refresh_bindings()
        if changed and w and h:  # not before the first layout (size 0 x 0)
            self.post_message(self.SizeChecked(small))

    # -- clock --------------------------------------------------------------
    def advance(self, t: float) -> list[dict]:
        """Move the round clock to t (robot ticks, card flip-backs) and redraw."""
        out = self.engine.advance(t)
        self.board.advance(t)
        self.sync()
        return out

    def step(self) -> list[dict]:
        """Exactly one robot tick, then redraw."""
        out = self.engine.step()
        self.board.advance(self.engine.t)
        self.sync()
        return out

    def sync(self) -> None:
        """Push the engine's state into the widgets (attributes down).

        Everything changes in the same frame: Textual re-renders every visible
        widget (from its line cache) once per frame, so one frame per robot
        step is cheaper than several small ones.
        """
        e = self.engine
        grid = self.grid
        if e.state >= 0:
            grid.pose = tuple(int(v) for v in e.pose)
        grid.in_control = e.in_control
        grid.alarm = bool(e.alarm_active)
        grid.stuck = bool(e.stuck)
        heat = self.heatmap
        if heat is not None:
            heat.robot_state = int(e.state) if e.state >= 0 else None
        s = e.stats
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
        if e.finished and not self._finished_posted:
            self._finished_posted = True
            self.post_message(self.RoundFinished(s))

    # -- live tuning --------------------------------------------------------
    def set_metric(self, metric: str) -> None:
        """Show and trigger on another metric."""
        self.metric = metric
        self._retune()

    def set_fraction(self, fraction: float) -> None:
        """Flag another share of states (heatmap and, for `robot`, the trigger)."""
        self.fraction = float(fraction)
        self._retune()

    def _retune(self) -> None:
        heat = self.heatmap
        if heat is not None:
            heat.metric = self.metric
            heat.fraction = self.fraction
        retune = getattr(self.engine.controller, "retune", None)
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
        # Space only where the controller hands control over on it (human-initiated).
        if action == "toggle":
            return bool(getattr(self.engine.controller, "uses_toggle", False))
        return True

    def action_toggle(self) -> None:
        out = self.engine.human_toggle(self.clock())
        self.sync()
        self.post_message(self.HumanInput("space", out))

    def action_robot(self, letter: str) -> None:
        out = self.engine.human_action(ACTION_INDEX[letter], self.clock())
        self.sync()
        self.post_message(self.HumanInput(letter, out))

    def action_card_cursor(self, drow: int, dcol: int) -> None:
        self.board.move_cursor(drow, dcol)

    def action_card_flip(self) -> None:
        self.board.flip_cursor()

    @on(CardBoard.Flipped)
    def _card_flipped(self) -> None:
        self.sync()
