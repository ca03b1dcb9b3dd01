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

from .sizing import CARD_GUTTER, CARD_SIZES, cards_size

FACE_DOWN = "?"
CLEARED_MARK = "·"
BACK_PATTERN = "░"
"""Texture of a face-down card's back, around the "?" (cards larger than the smallest)."""


def card_text(symbol: str, face_up: bool, cleared: bool, inner: tuple[int, int]) -> str:
    """What a card shows inside its border, `inner` = (columns, rows)."""
    if face_up or cleared:
        return symbol
    w, h = inner
    if w <= 3 and h <= 1:
        return FACE_DOWN
    rows = [BACK_PATTERN * w for _ in range(h)]
    mid = h // 2
    rows[mid] = rows[mid][: (w - 1) // 2] + FACE_DOWN + rows[mid][(w - 1) // 2 + 1 :]
    return "\n".join(rows)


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
        self._shown: tuple | None = None
        self.inner: tuple[int, int] = (CARD_SIZES[0][0] - 2, CARD_SIZES[0][1] - 2)
        """(columns, rows) inside the border."""

    def on_click(self, event: events.Click) -> None:
        event.stop()
        self.post_message(self.Clicked(self.index))

    def show(self, symbol: str, face_up: bool, cleared: bool, cursor: bool) -> None:
        """Update text and classes, only when something changed."""
        key = (symbol, face_up, cleared, cursor, self.inner)
        if key == self._shown:
            return
        self._shown = key
        self.update(card_text(symbol, face_up, cleared, self.inner))
        self.set_class(not (face_up or cleared), "-down")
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
        self.card_size = CARD_SIZES[0]
        """(width, height) of one card, border included (set by the screen with `configure`)."""

    def compose(self) -> ComposeResult:
        for i in range(self.game.rows * self.game.cols):
            yield Card(i)

    def on_mount(self) -> None:
        self.styles.grid_size_columns = self.game.cols
        self.styles.grid_size_rows = self.game.rows
        self.styles.grid_gutter_vertical = CARD_GUTTER
        self._apply_size()
        self.sync()

    def configure(self, card: tuple[int, int]) -> None:
        """Cards `card` = (width, height) large, border included."""
        card = tuple(card)
        if card == self.card_size:
            return
        self.card_size = card
        if self.is_mounted:
            self._apply_size()
            self.sync()

    def _apply_size(self) -> None:
        w, h = self.size_needed
        self.styles.width = w
        self.styles.height = h
        for card in self.query(Card):
            card.styles.width, card.styles.height = self.card_size
            card.inner = (max(1, self.card_size[0] - 2), max(1, self.card_size[1] - 2))

    @property
    def size_needed(self) -> tuple[int, int]:
        """(width, height) in cells of the board with its cards."""
        return cards_size(self.game.rows, self.game.cols, self.card_size)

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
