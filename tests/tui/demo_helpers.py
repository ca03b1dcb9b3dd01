"""Shared step of the demo tests: waiting for the supervision view."""

from __future__ import annotations


async def demo_view(pilot, tries: int = 200, every: float = 0.02):
    """The demo's supervision view once its policy is in and the view is mounted; fails if it never is.

    A deadline of `tries` checks `every` seconds apart, not a fixed wait.
    """
    app = pilot.app
    for _ in range(tries):
        if app.view is not None and app.view.is_mounted:
            await pilot.pause()
            return app.view
        await pilot.pause(every)
    raise AssertionError("the demo never showed the supervision view")
