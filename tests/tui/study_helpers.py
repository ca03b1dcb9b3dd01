"""Shared steps of the study-flow tests: a test-driven clock and walking the screens."""

from __future__ import annotations

from tui.screens.onboarding import PAGES, OnboardingScreen, PracticeScreen
from tui.screens.ready import ReadyScreen
from tui.screens.round import RoundScreen
from tui.screens.start import StartScreen


class FakeClock:
    """The app's clock: the test sets `t`; key presses are stamped with it."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


async def wait_for(pilot, screen_type):
    """Wait for a screen; on the way to a round, press Enter on its "get ready" screen."""
    for _ in range(50):
        await pilot.pause()
        if isinstance(pilot.app.screen, screen_type):
            return pilot.app.screen
        if isinstance(pilot.app.screen, ReadyScreen) and screen_type is RoundScreen:
            await pilot.press("enter")
    raise AssertionError(f"expected {screen_type.__name__}, on {type(pilot.app.screen).__name__}")


async def to_practice(pilot):
    """From the start screen (once its policy is ready) through every onboarding page to the practice."""
    for _ in range(50):
        await pilot.pause()
        if isinstance(pilot.app.screen, StartScreen) and pilot.app.screen.ready:
            break
    await pilot.press("enter")
    await wait_for(pilot, OnboardingScreen)
    for _ in range(len(PAGES)):
        await pilot.press("enter")
    return await wait_for(pilot, PracticeScreen)


async def to_first_round(pilot):
    """From the start screen through the instructions and the practice (n ends it) to round 1's screen."""
    await to_practice(pilot)
    await pilot.press("n")
    return await wait_for(pilot, RoundScreen)
