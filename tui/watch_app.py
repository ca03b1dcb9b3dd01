"""`handover watch`: the sessions of a folder, live, from a second terminal (SSH is fine).

A list of the sessions (status, where each stands, the round clock and the
counters) over the supervision view of the selected one: its robot, who is
in control, alarms, the trap, the cards and the counters at the live end of
its journal. An interval timer polls the folder (`core.analysis.live`):
only new bytes of each journal are read, the locks are only asked about,
nothing in the folder is written, created or locked. No mouse is needed:
↑/↓ pick a session, q quits.

Tests pass ``autopoll=False`` and fake clocks and call `poll()`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from rich.text import Text
from textual import on
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Container
from textual.css.query import NoMatches
from textual.widgets import DataTable, Header, Static

from core.analysis.live import FolderWatch, LiveRow, LiveSession, last_write_text, open_on
from core.errors import excerpt
from core.study.replay import describe_event

from .lifecycle import SignalExit
from .replay_app import LayoutOnly
from .themes import ThemedApp
from .widgets.footer import SteadyFooter
from .widgets.status import clock_text
from .widgets.supervision import WIDGETS_TCSS, SupervisionView

POLL_S = 0.5
"""Seconds between two looks at the folder (the view is never more than this behind the journal)."""
COLUMNS = ("id", "status", "stage", "clock", "targets", "matches", "handovers", "alarms")
PILOT_MARK = "*"
"""After a pilot session's id in the list."""
STATUS_STYLE = {"running": "bold cyan", "writing": "cyan", "complete": "green", "stopped": "yellow",
                "unreadable": "red", "starting": ""}


def row_cells(row: LiveRow) -> list[Text]:
    """The table cells of one session, each with a space after it (text from files is never markup)."""
    clock = "-" if row.clock_s is None else clock_text(row.clock_s)
    if row.clock_s is not None and row.remaining_s is not None:
        clock += f"/{clock_text(row.clock_s + row.remaining_s)}"
    pid = excerpt(row.participant, 24) + (PILOT_MARK if row.pilot else "")
    cells = [Text(pid), Text(row.status, style=STATUS_STYLE.get(row.status, "")), Text(excerpt(row.stage, 40)),
             Text(clock), *(Text(str(v), justify="right") for v in (row.targets, row.matches, row.handovers,
                                                                       row.alarms))]
    for c in cells:
        c.append(" ")
    return cells


def status_words(row: LiveRow) -> str:
    """The status of the selected session in words, with who holds it or when it was last written, and why what
    is shown may not be where it stands."""
    note = f"; {row.note}" if row.note else ""
    if row.holder:
        return f"{row.status} ({row.holder}){note}"
    if row.last_write_s is not None and row.status in ("writing", "stopped", "starting"):
        return f"{row.status} (no lock; written {last_write_text(row.last_write_s)}){note}"
    return row.status + note


class WatchApp(SignalExit, ThemedApp, App[int]):
    """The live experimenter's view of a sessions folder."""

    CSS_PATH = [WIDGETS_TCSS, "replay.tcss"]
    TITLE = "handover watch"
    BINDINGS = [Binding("q", "quit", "quit")]

    def __init__(
        self,
        folder: str | Path,
        *,
        participant: str | None = None,
        include_pilot: bool = True,
        interval: float = POLL_S,
        wall: Callable[[], float] = time.monotonic,
        epoch: Callable[[], float] = time.time,
        autopoll: bool = True,
        mono: bool = False,
        theme: str | None = None,
    ) -> None:
        super().__init__()
        self.setup_themes(theme)
        self.folder = FolderWatch(folder, include_pilot=include_pilot, wall=wall, epoch=epoch)
        self.wanted = participant
        """The session to select as soon as it appears (--participant)."""
        self.selected: str | None = None
        self.auto_pick = participant is None
        """No session asked for or picked by hand yet: the list follows the one being written (`open_on`)."""
        self.pick_note: str | None = None
        """Why the session shown is not one being written (None when it is, or was picked by hand)."""
        self.interval = float(interval)
        self.autopoll = autopoll
        self.mono = bool(mono) or self.no_color
        self.view: SupervisionView | None = None
        self._view_key: tuple | None = None
        self._rows: dict[str, list[str]] = {}
        self.polls = 0
        """Looks at the folder so far."""
        self.sub_title = excerpt(str(folder), 60)

    def compose(self) -> ComposeResult:
        yield Header()
        table: DataTable[Text] = DataTable(id="sessions", cursor_type="row", zebra_stripes=False, cell_padding=0)
        for name in COLUMNS:
            table.add_column(Text(name + " "), key=name)
        yield table
        with Container(id="main"):
            yield Static("", id="placeholder", markup=False)
        yield Static("", id="event-line", markup=False)
        yield SteadyFooter()

    async def on_mount(self) -> None:
        self.hook_signals()
        self.query_one("#sessions", DataTable).focus()
        await self.poll()
        if self.autopoll:
            self.set_interval(self.interval, self.poll)

    def on_unmount(self) -> None:
        self.unhook_signals()

    # -- polling --------------------------------------------------------------------
    async def poll(self) -> None:
        """Look at the folder once and show what changed (the timer calls it; tests call it)."""
        self.folder.poll()
        self.polls += 1
        try:
            self._update_table()
            await self._update_view()
        except NoMatches:
            pass  # the timer can fire while the app closes, after its widgets are gone

    def _update_table(self) -> None:
        table = self.query_one("#sessions", DataTable)
        rows = {r.participant: r for r in self.folder.rows()}
        cells = {pid: row_cells(row) for pid, row in rows.items()}
        if list(rows) != list(self._rows):
            # A session came or went (rare): lay the list out again, in id order.
            table.clear()
            for pid, row_text in cells.items():
                table.add_row(*row_text, key=pid)
        else:
            for pid, row_text in cells.items():
                for name, old, new in zip(COLUMNS, self._rows[pid], row_text, strict=True):
                    if old != new.plain:
                        table.update_cell(pid, name, new, update_width=True)
        self._rows = {pid: [c.plain for c in row_text] for pid, row_text in cells.items()}
        pick = self.selected if self.selected in rows else None
        if self.wanted in rows:
            pick, self.wanted = self.wanted, None
        if self.auto_pick:
            # Until someone picks by hand, open on the session being written, and move to one once it starts.
            pick, self.pick_note = open_on(list(rows.values()))
        elif pick is None and rows:
            pick = next(iter(rows))
        self.selected = pick
        if pick is not None and table.cursor_row != table.get_row_index(pick):
            table.move_cursor(row=table.get_row_index(pick))
        if self.folder.error:
            self.notify(self.folder.error, severity="warning", timeout=3)

    @on(DataTable.RowHighlighted, "#sessions")
    async def _highlighted(self, message: DataTable.RowHighlighted) -> None:
        if message.cursor_row != message.data_table.cursor_row:
            return  # a highlight the list's own relayout left behind, not a pick
        pid = message.row_key.value if message.row_key is not None else None
        if pid and pid != self.selected and pid in self._rows:
            self.selected = pid
            self.auto_pick, self.pick_note = False, None
            await self._update_view()

    # -- the selected session ------------------------------------------------------------
    @property
    def session(self) -> LiveSession | None:
        return self.folder.session(self.selected) if self.selected else None

    async def _update_view(self) -> None:
        session = self.session
        line = self.query_one("#event-line", Static)
        main = self.query_one("#main", Container)
        replay = session.replay if session is not None else None
        key = (self.selected, id(replay) if replay is not None else None)
        if key != self._view_key:
            self._view_key = key
            await main.remove_children()
            self.view = None
            if replay is None or session is None:
                await main.mount(Static("", id="placeholder", markup=False))
            else:
                view = SupervisionView(replay, LayoutOnly(session.layout), replay.cards, lambda: replay.t,
                                       mono=self.mono, show_heatmap=False, readonly=True, id="supervision")
                view.can_focus = False  # the list keeps the keys
                self.view = view
                await main.mount(view)
        if self.view is None:
            what = "no session in this folder yet" if session is None else \
                f"{excerpt(session.participant, 24)}: {excerpt(session.stage(), 40)}; no round played yet"
            self.query_one("#placeholder", Static).update(what)
        if session is None:
            line.update("")
            return
        row = session.row(self.folder.epoch())
        if self.view is not None and replay is not None:
            session.move_clock()
            self.view.board.advance(replay.t)
            self.view.sync()
        text = f"{excerpt(session.participant, 24)} · {status_words(row)}"
        if self.pick_note:
            text = f"{self.pick_note} · {text}"
        if replay is not None and replay.position:
            last = replay.events[replay.position - 1]
            where = "last event" if session.live_round else f"round {replay.timeline.index + 1} over, last event"
            text += f" · {where} at {last['t']:.1f} s: {describe_event(last)}"
        line.update(text)

