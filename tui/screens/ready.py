"""Before each timed round: which condition comes, and Enter when ready.

Without it a round's clock would start the moment the practice ends or the
SUS is submitted, while the participant is still reading.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Center, Vertical
from textual.screen import Screen
from textual.widgets import Static

from ..widgets.footer import SteadyFooter
from ..widgets.too_small import TooSmall
from ._size import SizeGuard
from .onboarding import CONDITION_TITLE
from .round import CONDITION_HINT


class ReadyScreen(SizeGuard, Screen[bool]):
    """Round N of M, its condition and its keys; Enter starts the round's clock."""

    BINDINGS = [Binding("enter", "begin", "Start the round")]

    def __init__(self, index: int, total: int, condition: str, round_s: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.index = index
        self.total = total
        self.condition = condition
        self.round_s = round_s

    def compose(self) -> ComposeResult:
        title = CONDITION_TITLE.get(self.condition, self.condition)
        hint = CONDITION_HINT.get(self.condition, self.condition)
        with Center():
            with Vertical(id="ready-box", classes="panel-box"):
                yield Static(f"[b]Round {self.index + 1} of {self.total}: {title}[/b]", classes="box-title")
                yield Static(
                    f"This round lasts {self.round_s:g} seconds. Keep the robot collecting balls and play the "
                    f"card game at the same time.\n\n{hint}\nCards: click, or w a s d and Enter."
                )
                yield Static("Press Enter when you are ready: the round's clock starts then.", classes="hint")
        yield SteadyFooter()
        yield TooSmall(id="screen-too-small")

    def action_begin(self) -> None:
        self.dismiss(True)
