"""System Usability Scale after a round: ten items on 1-5, keyboard first.

Each item is one focusable row: type 1-5 (the focus then moves to the next
item), or Left/Right to move the answer; Tab/Shift+Tab and Up/Down move
between items; a click on a number picks it. The SUS score shows once all
ten are answered; Ctrl+S submits, naming any unanswered items.
"""

from __future__ import annotations

from dataclasses import dataclass

from rich.text import Text
from textual import events, on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.message import Message
from textual.reactive import reactive
from textual.screen import Screen
from textual.widget import Widget
from textual.widgets import Button, Label, Static

from core.study.surveys import SUS_ANCHORS, SUS_ITEMS, sus_score

from ..widgets.footer import SteadyFooter
from ..widgets.too_small import TooSmall
from ._buttons import MouseButton
from ._size import SizeGuard

CELL = 5  # characters per answer box: " [3] "
ANCHORS = (SUS_ANCHORS[1].lower(), SUS_ANCHORS[5].lower())


class Likert(Widget, can_focus=True):
    """Five answer boxes 1..5; the value is None until one is picked."""

    BINDINGS = [
        Binding("left", "move(-1)", "Less", show=False),
        Binding("right", "move(1)", "More", show=False),
        Binding("up", "app.focus_previous", "Previous", show=False),
        Binding("down", "app.focus_next", "Next", show=False),
        Binding("1", "pick(1)", "Answer", key_display="1-5"),
        *(Binding(str(n), f"pick({n})", "Answer", show=False) for n in range(2, 6)),
    ]
    value: reactive[int | None] = reactive(None)

    @dataclass
    class Changed(Message):
        """An answer was picked or moved."""

        likert: Likert
        value: int

    def render(self) -> Text:
        text = Text(f"{ANCHORS[0]} ")
        for n in range(1, 6):
            style = "reverse bold" if n == self.value else ""
            text.append(f" [{n}] ", style=style)
        text.append(f" {ANCHORS[1]}")
        return text

    def _pick(self, value: int, advance: bool) -> None:
        self.value = value
        self.post_message(self.Changed(self, value))
        if advance:
            self.screen.focus_next()

    def action_pick(self, value: int) -> None:
        self._pick(value, advance=True)

    def action_move(self, delta: int) -> None:
        start = 3 if self.value is None else self.value + delta
        self._pick(min(5, max(1, start)), advance=False)

    def on_click(self, event: events.Click) -> None:
        offset = event.x - (len(ANCHORS[0]) + 1)
        if 0 <= offset < 5 * CELL:
            self._pick(offset // CELL + 1, advance=False)


class SusItem(Widget):
    """One statement with its answer row and an error line."""

    def __init__(self, index: int, text: str) -> None:
        super().__init__(id=f"sus-{index}", classes="sus-item")
        self.index = index
        self.text = text

    def compose(self) -> ComposeResult:
        yield Label(f"[b]{self.index + 1:>2}.[/b] {self.text}", classes="sus-question")
        yield Likert(id=f"sus-likert-{self.index}")
        yield Label("", classes="sus-error")

    @property
    def likert(self) -> Likert:
        return self.query_one(Likert)

    def show_missing(self, missing: bool) -> None:
        self.query_one(".sus-error", Label).update("Please pick 1 to 5." if missing else "")
        self.set_class(missing, "-invalid")


class SusScreen(SizeGuard, Screen[dict]):
    """Dismisses with {"items": [10 answers 1-5], "score": SUS 0-100}."""

    AUTO_FOCUS = "Likert"
    """Focused when the screen shows (Textual's own lookup: a screen torn down while it mounts finds
    nothing and goes on, where a query of our own raised)."""

    BINDINGS = [
        Binding("ctrl+s", "submit", "Submit"),
        Binding("tab", "app.focus_next", "Next item"),
        Binding("shift+tab", "app.focus_previous", "Previous item"),
    ]

    def __init__(self, round_number: int, **kwargs) -> None:
        super().__init__(**kwargs)
        self.round_number = round_number
        self.items = SUS_ITEMS
        self.error = ""

    def compose(self) -> ComposeResult:
        with Vertical(id="sus-form", classes="survey"):
            yield Static(
                f"[b]Usability of round {self.round_number}[/b] (SUS)\n"
                "For each statement type 1 (strongly disagree) to 5 (strongly agree); "
                "Left/Right change an answer, Up/Down or Tab move between statements.",
                classes="survey-title",
            )
            with VerticalScroll(classes="survey-body"):
                for i, text in enumerate(self.items):
                    yield SusItem(i, text)
            with Horizontal(classes="survey-actions"):
                yield Static("Score: -", id="sus-score", classes="survey-score")
                yield Static("", id="sus-message", classes="survey-message")
                yield MouseButton("Submit (Ctrl+S)", id="sus-submit", variant="primary")
        yield SteadyFooter()
        yield TooSmall(id="screen-too-small")

    def answers(self) -> list[int | None]:
        return [item.likert.value for item in self.query(SusItem)]

    @on(Likert.Changed)
    def _changed(self, event: Likert.Changed) -> None:
        item = event.likert.parent
        if isinstance(item, SusItem):
            item.show_missing(False)
        answers = self.answers()
        if all(a is not None for a in answers):
            self.query_one("#sus-score", Static).update(f"Score: {sus_score(answers):.1f}")
            self.query_one("#sus-message", Static).update("")

    @on(Button.Pressed, "#sus-submit")
    def _pressed(self) -> None:
        self.action_submit()

    def action_submit(self) -> None:
        answers = self.answers()
        missing = [item for item in self.query(SusItem) if item.likert.value is None]
        if missing:
            for item in missing:
                item.show_missing(True)
            self.error = "Still to answer: " + ", ".join(str(i.index + 1) for i in missing) + "."
            self.query_one("#sus-message", Static).update(self.error)
            missing[0].likert.focus()
            return
        items = [a for a in answers if a is not None]  # all of them: none is missing
        self.dismiss({"items": items, "score": float(sus_score(items))})
