"""The memory-matching board, drawn from `core.study.cards.CardGame`.

Each card is a small widget: a mouse click flips it. The keyboard moves a
cursor (`move_cursor`) and flips the card under it (`flip_cursor`); the keys
themselves are bound by the screen (`SupervisionView`), so that robot keys and
card keys never overlap. The board posts `CardBoard.Flipped` after every
flip so the screen can update its status line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from textual import events, on
from textual.app import ComposeResult
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Static

FACE_DOWN = "?"
CLEARED_MARK = "·"


class Card(Static):
    """One card slot; a click asks the board to flip it."""

    @dataclass
    class Clicked(Message):
        """The card was clicked."""

        index: int
        """Card index on the board (row-major)."""

    def __init__(self, index: int) -> None:
        super().__init__(FACE_DOWN, id=f"card-{index}", classes="card", markup=False)
        self.index = index
        self._shown: tuple[str, bool, bool, bool] | None = None

    def on_click(self, event: events.Click) -> None:
        event.stop()
        self.post_message(self.Clicked(self.index))

    def show(self, symbol: str, face_up: bool, cleared: bool, cursor: bool) -> None:
        """Update text and classes, only when something changed."""
        key = (symbol, face_up, cleared, cursor)
        if key == self._shown:
            return
        self._shown = key
        self.update(symbol if face_up or cleared else FACE_DOWN)
        self.set_class(face_up, "-up")
        self.set_class(cleared, "-cleared")
        self.set_class(cursor, "-cursor")


class CardBoard(Widget):
    """A grid of cards over one CardGame; `clock()` gives the round time."""

    @dataclass
    class Flipped(Message):
        """A card was turned (by click or key)."""

        board: "CardBoard"
        """The board that flipped it."""
        index: int
        """Card index."""
        events: list[dict]
        """Events the game emitted (flip, match, mismatch, ...)."""

        @property
        def control(self) -> "CardBoard":
            return self.board

    def __init__(
        self,
        game: Any,
        clock: Callable[[], float],
        *,
        name: str | None = None,
        id: str | None = None,
        classes: str | None = None,
    ) -> None:
        super().__init__(name=name, id=id, classes=classes)
        self.game = game
        self.clock = clock

    def compose(self) -> ComposeResult:
        for i in range(self.game.rows * self.game.cols):
            yield Card(i)

    def on_mount(self) -> None:
        self.styles.grid_size_columns = self.game.cols
        self.styles.grid_size_rows = self.game.rows
        w, h = self.size_needed
        self.styles.width = w
        self.styles.height = h
        self.sync()

    @property
    def size_needed(self) -> tuple[int, int]:
        """(width, height) in cells of the board with its cards (see widgets.tcss)."""
        return self.game.cols * 6 - 1, self.game.rows * 3

    def sync(self) -> None:
        """Show the game's current state on the cards."""
        g = self.game
        n = len(g.cards)
        cursor = g.cursor_index
        for card in self.query(Card):
            i = card.index
            if i >= n:
                card.display = False
                continue
            card.display = True
            card.show(g.cards[i], g.face_up[i], g.cleared[i], i == cursor)

    def advance(self, t: float) -> list[dict]:
        """Let delayed turns happen (mismatch turned back, new board dealt)."""
        out = self.game.advance(t)
        if out:
            self.sync()
        return out

    def flip(self, index: int) -> list[dict]:
        """Flip a card now."""
        out = self.game.flip(index, self.clock())
        self.sync()
        self.post_message(self.Flipped(self, index, out))
        return out

    def flip_cursor(self) -> list[dict]:
        return self.flip(self.game.cursor_index)

    def move_cursor(self, drow: int, dcol: int) -> None:
        self.game.move_cursor(drow, dcol)
        self.sync()

    def card(self, index: int) -> Card:
        """The widget of one card (tests click it)."""
        return self.query_one(f"#card-{index}", Card)

    @on(Card.Clicked)
    def _clicked(self, message: Card.Clicked) -> None:
        message.stop()
        self.flip(message.index)
