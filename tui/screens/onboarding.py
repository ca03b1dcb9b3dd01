"""Onboarding: what the two tasks and the two conditions are, then an untimed practice.

`OnboardingScreen` pages through the instructions (Enter / → next, ← back);
`PracticeScreen` is a round without a clock limit (unless the study config
sets `practice_s`) in which the participant plays the cards and drives the
robot; `c` switches between the two conditions and `n` ends the practice.
Nothing of the practice enters the session record (the journal notes it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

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
from .round import CONDITION_HINT, RoundScreen

PAGES = (
    (
        "Two tasks at once",
        "In this study you do two things at the same time:\n\n"
        "  • [b]Supervise a robot[/b] (the panel titled robot) that drives around a small maze looking for a "
        "tennis ball ●. Each time it reaches the ball, it counts one target and starts again somewhere else.\n"
        "  • [b]Play a memory game[/b] (the panel titled cards): find pairs of matching cards.\n\n"
        "Goal: the robot should find as many balls as possible, and you should find as many "
        "card pairs as possible. There are two rounds of {round_s:g} seconds each.",
    ),
    (
        "The robot",
        "The robot is the arrow in the maze (↑ ↗ → ...), pointing where it faces; ◆ marks it on the confidence "
        "maps. It moves by itself, {rate:g} actions a second.\n\n"
        "  • The ball ● is its target. The trap ✖ catches it for {trap:g} seconds.\n"
        "  • The panel titled confidence by heading shows how confident the robot is in every place and "
        "direction (magenta with ! = it is unsure there; h shows another direction when only one fits).\n\n"
        "When you control the robot, three keys drive it:\n"
        "    ← or l   turn left      → or r   turn right      ↑ or f   one step forward",
    ),
    (
        "The memory game",
        "Cards lie face down. Turn two: if they match, they stay open and you score a pair; "
        "if not, they turn back after a moment. A cleared board is dealt anew.\n\n"
        "  • Click a card with the mouse, or\n"
        "  • move the card cursor with w a s d and turn the card with Enter.\n\n"
        "The card keys never move the robot and the robot keys never turn a card.",
    ),
    (
        "Robot-initiated round",
        "In one round [b]the robot asks for help[/b]: when it is unsure, it stops, beeps and shows "
        "an ALARM banner. Give it [b]one[/b] action (← → or ↑). It then checks again: if it is sure now "
        "it goes on by itself, otherwise it asks again.",
    ),
    (
        "Human-initiated round",
        "In the other round [b]you decide[/b] when to help: press [b]Space[/b] to take control, "
        "drive with ← → ↑ for as long as you like, and press Space again to hand control back. "
        "While you hold control the robot does not move by itself.",
    ),
    (
        "Practice",
        "Next is a practice {practice_length}. Try the memory game and both ways of helping the robot:\n\n"
        "  • press [b]c[/b] to switch between the robot asking and you taking over,\n"
        "  • press [b]n[/b] when you are ready to start the first real round.\n\n"
        "Your first round will be: [b]{first}[/b].",
    ),
)
def practice_length(practice_s: float) -> str:
    """How the instructions describe the practice: untimed, or its length."""
    return "without a time limit" if practice_s <= 0 else f"of {practice_s:g} seconds"


CONDITION_TITLE = {"robot": "robot-initiated (the robot asks)", "human": "human-initiated (you take over with Space)"}


class OnboardingScreen(SizeGuard, Screen[bool]):
    """Instruction pages; dismisses True after the last one."""

    BINDINGS = [
        # The same keys; the footer names what they do on this page (check_action picks one).
        Binding("enter,right", "next_page", "Next"),
        Binding("enter,right", "start_practice", "Start practice"),
        Binding("left,backspace", "previous_page", "Back"),
    ]

    def __init__(self, config: Any, condition_order: list[str], **kwargs) -> None:
        super().__init__(**kwargs)
        self.fill = {
            "round_s": float(config.study.round_s),
            "rate": float(config.study.action_rate_hz),
            "trap": float(config.study.trap_penalty_s),
            "first": CONDITION_TITLE.get(condition_order[0], condition_order[0]),
            "practice_length": practice_length(float(config.study.practice_s)),
        }
        self.page = 0

    def compose(self) -> ComposeResult:
        with Center():
            with Vertical(id="onboarding-box", classes="panel-box"):
                yield Static("", id="onboarding-title", classes="box-title")
                yield Static("", id="onboarding-page")
                yield Static("", id="onboarding-progress", classes="hint")
                yield MouseButton("Next", id="onboarding-next", variant="primary")
        yield SteadyFooter()
        yield TooSmall(id="screen-too-small")

    def on_mount(self) -> None:
        self._show()

    def _show(self) -> None:
        title, body = PAGES[self.page]
        self.query_one("#onboarding-title", Static).update(f"[b]{title}[/b]")
        self.query_one("#onboarding-page", Static).update(body.format(**self.fill))
        last = self.page == len(PAGES) - 1
        self.query_one("#onboarding-progress", Static).update(
            f"Page {self.page + 1} of {len(PAGES)} · Enter: {'start the practice' if last else 'next'} · ←: back"
        )
        self.query_one("#onboarding-next", MouseButton).label = "Start practice" if last else "Next"
        self.refresh_bindings()

    @property
    def on_last_page(self) -> bool:
        return self.page == len(PAGES) - 1

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "next_page" and self.on_last_page or action == "start_practice" and not self.on_last_page:
            return False
        return super().check_action(action, parameters)

    @on(Button.Pressed, "#onboarding-next")
    def action_next_page(self) -> None:
        if self.on_last_page:
            self.dismiss(True)
            return
        self.page += 1
        self._show()

    def action_start_practice(self) -> None:
        self.dismiss(True)

    def action_previous_page(self) -> None:
        self.page = max(0, self.page - 1)
        self._show()


class PracticeScreen(RoundScreen):
    """An untimed round to try both conditions; `n` ends it."""

    BINDINGS = [
        Binding("n", "end_practice", "Start the real round"),
        Binding("c", "switch_condition", "Switch condition"),
    ]

    def __init__(self, make_engine: Callable[[str], Any], condition: str, **kwargs) -> None:
        self.make_engine = make_engine
        super().__init__(make_engine(condition), condition=condition, **kwargs)
        self.switches = 0
        """Times the participant switched the practice condition."""

    def _banner_text(self) -> str:
        if getattr(self, "_held_at", None) is not None:
            return super()._banner_text()
        hint = CONDITION_HINT.get(self.condition, self.condition)
        if self.engine.started and self.engine.alarm_active:
            hint = "[b reverse] ALARM [/] the robot needs one action from you (←/→/↑)"
        duration = float(self.engine.config.duration_s)
        length = "no time limit" if duration <= 0 else f"{duration:g} s"
        return f"[b]Practice[/b] ({length} · n: start the real round · c: switch condition) · {hint}"

    def on_mount(self) -> None:
        # Textual also runs RoundScreen.on_mount (it calls the handler of every class): no super() here, or
        # the practice would start its engine and its clock twice.
        self.query_one("#round-banner", Static).add_class("-practice")

    async def action_switch_condition(self) -> None:
        # Whatever the practice started with, `c` alternates the two study conditions.
        self.condition = "robot" if self.condition != "robot" else "human"
        self.switches += 1
        t = self.now()
        self.engine = self.make_engine(self.condition)
        old = self.view
        view = self._make_view()
        await old.remove()
        await self.mount(view, after=self.query_one("#round-banner"))
        # The new engine's clock starts where the practice is now.
        if self.autotick:
            self.engine.clock = self.now
        out = self.engine.start(t)
        view.sync()
        view.focus()
        self._on_events(out, True)
        self._refresh_banner()

    def action_end_practice(self) -> None:
        if not self._done:
            self.engine.finish(self.now(), reason="stopped")
            self._finish(self.engine.t, "stopped")
