"""NASA-TLX after a round: six 0-100 scales, keyboard first.

Type a number in each field (Tab or Enter moves on, Up/Down change it by 5,
Shift+Up/Down by 1); the raw TLX score (mean of the six) shows as soon as all
six are valid. Ctrl+S (or Enter on the last field) submits; missing or
out-of-range answers are named instead.
"""

from __future__ import annotations

from dataclasses import dataclass

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.message import Message
from textual.screen import Screen
from textual.validation import Integer
from textual.widget import Widget
from textual.widgets import Button, Input, Label, Static

from core.study.surveys import TLX_QUESTIONS, TLX_SCALES, tlx_score

from ..widgets.footer import SteadyFooter
from ..widgets.too_small import TooSmall
from ._buttons import MouseButton
from ._size import SizeGuard

TLX_STEP = 5
"""Up/Down move a rating by the paper form's tick spacing."""


class ScoreInput(Input):
    """An integer field whose value Up/Down move in steps."""

    BINDINGS = [
        Binding("up", f"bump({TLX_STEP})", f"+{TLX_STEP}", show=False),
        Binding("down", f"bump(-{TLX_STEP})", f"-{TLX_STEP}", show=False),
        Binding("shift+up", "bump(1)", "+1", show=False),
        Binding("shift+down", "bump(-1)", "-1", show=False),
    ]

    def action_bump(self, delta: int) -> None:
        try:
            value = int(self.value) + delta
        except ValueError:
            value = 50  # an empty field starts mid-scale
        self.value = str(min(100, max(0, value)))
        self.cursor_position = len(self.value)


class TlxScale(Widget):
    """One TLX subscale: question, number field, a bar and its error line."""

    @dataclass
    class Changed(Message):
        """The answer changed; value is None while it is missing or invalid."""

        scale: TlxScale
        value: int | None

    def __init__(self, key: str, **kwargs) -> None:
        super().__init__(id=f"tlx-{key}", classes="tlx-scale", **kwargs)
        self.key = key
        self.value: int | None = None

    def compose(self) -> ComposeResult:
        q = TLX_QUESTIONS[self.key]
        title, question, low, high = q["title"], q["question"], q["low"], q["high"]
        yield Label(f"[b]{title}[/b]  {question}", classes="tlx-question")
        with Horizontal(classes="tlx-row"):
            yield ScoreInput(
                placeholder="0-100",
                type="integer",
                max_length=3,
                validators=[Integer(minimum=0, maximum=100)],
                valid_empty=False,
                id=f"tlx-input-{self.key}",
                classes="tlx-input",
            )
            yield Static(self._bar(None, low, high), classes="tlx-bar")
        yield Label("", classes="tlx-error")

    @property
    def input(self) -> ScoreInput:
        return self.query_one(ScoreInput)

    def _bar(self, value: int | None, low: str, high: str) -> str:
        width = 40
        if value is None:
            track = "·" * (width + 1)
        else:
            pos = round(value / 100 * width)
            track = "─" * pos + "●" + "─" * (width - pos)
        return f"{low} ├{track}┤ {high}"

    @on(Input.Changed)
    def _changed(self, event: Input.Changed) -> None:
        event.stop()
        ok = event.validation_result is not None and event.validation_result.is_valid
        self.value = int(event.value) if ok else None
        q = TLX_QUESTIONS[self.key]
        self.query_one(".tlx-bar", Static).update(self._bar(self.value, q["low"], q["high"]))
        error = self.query_one(".tlx-error", Label)
        if event.value and not ok:
            error.update("Enter a whole number from 0 to 100.")
        else:
            error.update("")
        self.set_class(bool(event.value) and not ok, "-invalid")
        self.post_message(self.Changed(self, self.value))

    def show_missing(self) -> None:
        """Flag the field on submit: an out-of-range entry keeps its own message."""
        text = ("Enter a whole number from 0 to 100." if self.input.value.strip()
                else "Please answer this scale (0 to 100).")
        self.query_one(".tlx-error", Label).update(text)
        self.add_class("-invalid")


class TlxScreen(SizeGuard, Screen[dict]):
    """Dismisses with {scale: 0-100, ..., "score": raw TLX}."""

    AUTO_FOCUS = "ScoreInput"
    """Focused when the screen shows (Textual's own lookup: a screen torn down while it mounts finds
    nothing and goes on, where a query of our own raised)."""

    BINDINGS = [
        Binding("ctrl+s", "submit", "Submit"),
        Binding("tab", "app.focus_next", "Next field", show=True),
        Binding("shift+tab", "app.focus_previous", "Previous field", show=True),
    ]

    def __init__(self, round_number: int, **kwargs) -> None:
        super().__init__(**kwargs)
        self.round_number = round_number
        self.keys = TLX_SCALES
        self.error = ""

    def compose(self) -> ComposeResult:
        with Vertical(id="tlx-form", classes="survey"):
            yield Static(
                f"[b]Workload after round {self.round_number}[/b] (NASA-TLX)\n"
                "Rate each scale from 0 to 100. Type a number; Up/Down change it by 5, "
                "Shift+Up/Down by 1; Tab or Enter moves to the next scale.",
                classes="survey-title",
            )
            with VerticalScroll(classes="survey-body"):
                for key in self.keys:
                    yield TlxScale(key)
            with Horizontal(classes="survey-actions"):
                yield Static("Score: -", id="tlx-score", classes="survey-score")
                yield Static("", id="tlx-message", classes="survey-message")
                yield MouseButton("Submit (Ctrl+S)", id="tlx-submit", variant="primary")
        yield SteadyFooter()
        yield TooSmall(id="screen-too-small")

    def values(self) -> dict[str, int | None]:
        return {scale.key: scale.value for scale in self.query(TlxScale)}

    @on(TlxScale.Changed)
    def _update_score(self) -> None:
        values = self.values()
        score = self.query_one("#tlx-score", Static)
        if all(v is not None for v in values.values()):
            score.update(f"Score: {tlx_score(values):.1f}")
            self.query_one("#tlx-message", Static).update("")
        else:
            score.update("Score: -")

    @on(Input.Submitted)
    def _enter(self, event: Input.Submitted) -> None:
        inputs = list(self.query(ScoreInput))
        if event.input is inputs[-1]:
            self.action_submit()
        else:
            at = next(i for i, field in enumerate(inputs) if field is event.input)
            inputs[at + 1].focus()

    @on(Button.Pressed, "#tlx-submit")
    def _pressed(self) -> None:
        self.action_submit()

    def action_submit(self) -> None:
        values = self.values()
        missing = [scale for scale in self.query(TlxScale) if scale.value is None]
        if missing:
            for scale in missing:
                scale.show_missing()
            names = ", ".join(TLX_QUESTIONS[s.key]["title"] for s in missing)
            invalid = [TLX_QUESTIONS[s.key]["title"] for s in missing if s.input.value.strip()]
            self.error = f"Still to answer: {names}."
            if invalid:
                self.error += f" Not a whole number from 0 to 100: {', '.join(invalid)}."
            self.query_one("#tlx-message", Static).update(self.error)
            missing[0].input.focus()
            return
        answered = {key: v for key, v in values.items() if v is not None}  # all of them: none is missing
        self.dismiss({**answered, "score": float(tlx_score(answered))})
