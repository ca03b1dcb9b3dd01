"""Last screen: both rounds at a glance and where the log was written."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Center, Vertical
from textual.screen import Screen
from textual.widgets import DataTable, Static

from ..safe import plain
from ..widgets.footer import SteadyFooter
from ..widgets.too_small import TooSmall
from ._size import SizeGuard

COLUMNS = (
    ("round", "Round"),
    ("condition", "Condition"),
    ("targets_found", "Targets"),
    ("traps", "Traps"),
    ("matches", "Matches"),
    ("handovers", "Handovers"),
    ("alarms", "Alarms"),
    ("tlx", "TLX"),
    ("sus", "SUS"),
)


def summary_rows(rounds: list[dict]) -> list[tuple[str, ...]]:
    """One row of plain strings per logged round."""
    rows: list[tuple[str, ...]] = []
    for r in rounds:
        tlx = r.get("tlx") or {}
        sus = r.get("sus") or {}
        rows.append(
            (
                str(int(r.get("index", len(rows))) + 1),
                str(r.get("condition", "?")),
                str(r.get("targets_found", "")),
                str(r.get("traps", "")),
                str(r.get("matches", "")),
                str(r.get("handovers", "")),
                str(r.get("alarms", "")),
                f"{tlx['score']:.1f}" if "score" in tlx else "-",
                f"{sus['score']:.1f}" if "score" in sus else "-",
            )
        )
    return rows


class EndScreen(SizeGuard, Screen[None]):
    """Thanks the participant; q leaves the app."""

    BINDINGS = [Binding("q", "app.quit_study", "Quit"), Binding("enter", "app.quit_study", "Quit", show=False)]

    def __init__(self, rounds: list[dict], log_path: str, pilot: bool = False, **kwargs) -> None:
        super().__init__(**kwargs)
        self.rounds = rounds
        self.log_path = log_path
        self.pilot = pilot

    def compose(self) -> ComposeResult:
        with Center():
            with Vertical(id="end-box", classes="panel-box"):
                yield Static("[b]Thank you! The session is complete.[/b]", classes="box-title")
                yield DataTable(id="end-table", show_cursor=False, zebra_stripes=True)
                yield Static(
                    f"Session log: {plain(self.log_path)}" + ("  (pilot)" if self.pilot else ""), id="end-path",
                    markup=False,  # a path is shown as written, never read as markup
                )
                yield Static("Press q to quit.", classes="hint")
        yield SteadyFooter()
        yield TooSmall(id="screen-too-small")

    def on_mount(self) -> None:
        table = self.query_one(DataTable)
        for key, title in COLUMNS:
            table.add_column(title, key=key)
        for row in summary_rows(self.rounds):
            table.add_row(*row)
