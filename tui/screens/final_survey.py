"""The final survey: two forced choices between the rounds, demographics, free text.

The forced choices are asked as "first round" / "second round" (with a
one-line reminder of each round), and stored by condition ("robot" for the
robot-initiated round, "human" for the human-initiated one), as the log and
the analysis expect.
"""

from __future__ import annotations

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.screen import Screen
from textual.widgets import Button, Label, RadioButton, RadioSet, Static, TextArea

from core.study.surveys import AGE_RANGES, FINAL_QUESTIONS, GAMING, free_text_problem, validate_final_survey

from ..widgets.footer import SteadyFooter
from ..widgets.too_small import TooSmall
from ._buttons import MouseButton
from ._size import SizeGuard

REMINDER = {
    "robot": "the robot called you with an alarm when unsure",
    "human": "you took control yourself with Space",
}
ORDINALS = ("First", "Second")


MISSING_TITLES = {
    "more_effort": "mental effort",
    "more_intelligent": "more intelligent",
    "age_range": "age range",
    "gaming": "video games",
}
"""How the "still to answer" message names each choice question."""


class FinalSurveyScreen(SizeGuard, Screen[dict]):
    """Dismisses with {"more_effort", "more_intelligent", "age_range", "gaming", "free_text"}."""

    AUTO_FOCUS = ""
    """No focus as the screen shows: the first question is focused once the form is laid out
    (`_first_question_in_view`), by a lookup that finds nothing and goes on when the screen is torn down
    while it mounts."""

    BINDINGS = [
        Binding("ctrl+s", "submit", "Submit"),
        Binding("tab", "app.focus_next", "Next question"),
        Binding("shift+tab", "app.focus_previous", "Previous question"),
    ]

    def __init__(self, condition_order: list[str], **kwargs) -> None:
        super().__init__(**kwargs)
        self.condition_order = list(condition_order)
        self.error = ""

    def _round_choices(self) -> list[RadioButton]:
        return [
            RadioButton(f"{ORDINALS[i]} round ({REMINDER.get(c, c)})")
            for i, c in enumerate(self.condition_order)
        ]

    def compose(self) -> ComposeResult:
        with Vertical(id="final-form", classes="survey"):
            yield Static(
                "[b]Last questions[/b]\nUp/Down pick an answer, Space or Enter confirms it, "
                "Tab moves to the next question. Ctrl+S submits.",
                classes="survey-title",
            )
            with VerticalScroll(classes="survey-body"):
                yield Label(FINAL_QUESTIONS["more_effort"]["question"], classes="final-question")
                with RadioSet(id="more_effort", classes="final-choice"):
                    yield from self._round_choices()
                yield Label(FINAL_QUESTIONS["more_intelligent"]["question"], classes="final-question")
                with RadioSet(id="more_intelligent", classes="final-choice"):
                    yield from self._round_choices()
                yield Label(FINAL_QUESTIONS["age_range"]["question"], classes="final-question")
                with RadioSet(id="age_range", classes="final-choice"):
                    for label in AGE_RANGES:
                        yield RadioButton(label)
                yield Label(FINAL_QUESTIONS["gaming"]["question"], classes="final-question")
                with RadioSet(id="gaming", classes="final-choice"):
                    for label in GAMING:
                        yield RadioButton(label)
                yield Label(FINAL_QUESTIONS["free_text"]["question"], classes="final-question")
                yield TextArea(id="free_text", classes="final-text")
            with Horizontal(classes="survey-actions"):
                yield Static("", id="final-message", classes="survey-message")
                yield MouseButton("Submit (Ctrl+S)", id="final-submit", variant="primary")
        yield SteadyFooter()
        yield TooSmall(id="screen-too-small")

    def on_mount(self) -> None:
        self.call_after_refresh(self._first_question_in_view)

    def _first_question_in_view(self) -> None:
        # Focused as the screen shows (Textual's auto focus), the RadioSet scrolls its highlighted answer into a
        # view not yet laid out, which scrolls the first question off the top at 80x24.
        for radio_set in self.query("#more_effort"):
            radio_set.focus()

    def answers(self) -> dict[str, str | None]:
        """Current answers, None where a choice is still open."""

        def picked(name: str, values) -> str | None:
            index = self.query_one(f"#{name}", RadioSet).pressed_index
            return values[index] if index >= 0 else None

        return {
            "more_effort": picked("more_effort", self.condition_order),
            "more_intelligent": picked("more_intelligent", self.condition_order),
            "age_range": picked("age_range", AGE_RANGES),
            "gaming": picked("gaming", GAMING),
            "free_text": self.query_one("#free_text", TextArea).text.strip(),
        }

    @on(RadioSet.Changed)
    def _changed(self, event: RadioSet.Changed) -> None:
        event.radio_set.remove_class("-invalid")
        if self.error:
            # Keep the message true as questions get answered: name only what is still open.
            titles = [t for name, t in MISSING_TITLES.items() if self.answers()[name] is None]
            self.error = "Still to answer: " + ", ".join(titles) + "." if titles else ""
            self.query_one("#final-message", Static).update(self.error)

    @on(Button.Pressed, "#final-submit")
    def _pressed(self) -> None:
        self.action_submit()

    @on(TextArea.Changed, "#free_text")
    def _text_changed(self, event: TextArea.Changed) -> None:
        # Say at once when the text is too long (a paste of a whole file), not only at submit.
        too_long = free_text_problem(event.text_area.text.strip())
        if too_long or self.error.startswith("Your text has"):
            self.error = too_long or ""
            self.query_one("#final-message", Static).update(self.error)

    def action_submit(self) -> None:
        answers = self.answers()
        too_long = free_text_problem(answers["free_text"] or "")
        if too_long:
            self.error = too_long
            self.query_one("#final-message", Static).update(self.error)
            self.query_one("#free_text", TextArea).focus()
            return
        missing = [name for name, value in answers.items() if value is None]
        if missing:
            titles = MISSING_TITLES
            for name in missing:
                self.query_one(f"#{name}", RadioSet).add_class("-invalid")
            self.error = "Still to answer: " + ", ".join(titles[n] for n in missing) + "."
            self.query_one("#final-message", Static).update(self.error)
            self.query_one(f"#{missing[0]}", RadioSet).focus()
            return
        self.dismiss(validate_final_survey(answers))
