"""First screen: who the participant is and the order of the two conditions."""

from __future__ import annotations

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Center, Vertical
from textual.screen import Screen
from textual.widgets import Button, Static

from ..widgets.footer import SteadyFooter
from ..widgets.too_small import TooSmall
from ._buttons import MouseButton
from ._size import SizeGuard

CONDITION_NAMES = {
    "robot": "robot-initiated (the robot raises an alarm when it is unsure)",
    "human": "human-initiated (you take over with Space when you want)",
}


EXPERIMENTER_KEYS = (
    ("Ctrl+Q Ctrl+Q", "stop the session later (twice within 2 s; then --resume)"),
    ("q", "quit now, before the session starts"),
)
"""Keys for the experimenter: listed on this screen, never in the participant's footer."""


def experimenter_keys_text() -> str:
    return "[b]Experimenter keys[/b]\n" + "\n".join(f"  {key:<14} {what}" for key, what in EXPERIMENTER_KEYS)


class StartScreen(SizeGuard, Screen[bool]):
    """Shows the participant id, condition order and settings; Enter begins."""

    BINDINGS = [
        Binding("enter", "begin", "Begin"),
        Binding("q", "app.quit_study", "Quit"),
    ]

    def __init__(
        self,
        participant: str,
        condition_order: list[str],
        *,
        pilot: bool = False,
        order_source: str = "counterbalanced",
        details: list[str] | None = None,
        resume_text: str | None = None,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.participant = participant
        self.condition_order = list(condition_order)
        self.pilot = pilot
        self.order_source = order_source
        self.details = details or []
        self.resume_text = resume_text
        """What a resumed session continues with ("round 2", "the surveys of round 1", ...), else None."""
        self.ready = False
        self.status = "Preparing ..."
        """True once the policy and the session log are ready; Begin waits for it."""

    def compose(self) -> ComposeResult:
        lines = [f"[b]Participant[/b]  {self.participant}" + ("   [reverse] PILOT [/reverse]" if self.pilot else "")]
        lines.append(f"[b]Condition order[/b] ({self.order_source})")
        for i, cond in enumerate(self.condition_order):
            lines.append(f"  Round {i + 1}: {CONDITION_NAMES.get(cond, cond)}")
        lines.extend(self.details)
        if self.resume_text is not None:
            lines.append("")
            lines.append(f"[b]Resuming[/b] with {self.resume_text}.")
        with Center():
            with Vertical(id="start-box", classes="panel-box"):
                yield Static("[b]Supervising a robot while playing a memory game[/b]", classes="box-title")
                yield Static("\n".join(lines), id="start-info")
                yield Static("Preparing ...", id="start-status")
                yield Static("Press Enter (or the button) when the participant is ready.", classes="hint")
                yield Static(experimenter_keys_text(), id="start-keys", classes="hint")
                yield MouseButton("Begin", id="begin", variant="primary", disabled=True)
        yield SteadyFooter()
        yield TooSmall(id="screen-too-small")

    def set_status(self, text: str, ready: bool) -> None:
        """Show what is being prepared; Begin works once ready."""
        self.ready = ready
        self.status = text
        if self.is_mounted:
            self._apply_status()

    def on_mount(self) -> None:
        self._apply_status()

    def _apply_status(self) -> None:
        self.query_one("#start-status", Static).update(self.status)
        button = self.query_one("#begin", MouseButton)
        button.disabled = not self.ready

    @on(Button.Pressed, "#begin")
    def action_begin(self) -> None:
        if not self.ready:
            self.notify("Still preparing; one moment.")
            return
        self.dismiss(True)
