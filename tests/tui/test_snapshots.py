"""Snapshots of the demo's main screen at fixed sizes, the clock stopped, fixed seeds.

Update after an intended change of the look with
`.venv/bin/python -m pytest tests/tui/test_snapshots.py --snapshot-update`.
"""

from __future__ import annotations

from tui.demo_app import DemoApp


async def _settle(pilot):
    app = pilot.app
    for _ in range(200):
        await pilot.pause(0.02)
        if app.view is not None and app.view.is_mounted:
            break
    for _ in range(4):
        app.step()
    await pilot.pause()


def test_main_screen_160x50(snap_compare, policy):
    app = DemoApp(policy.layout, policy=policy, controller="autonomous", autoplay=False)
    assert snap_compare(app, terminal_size=(160, 50), run_before=_settle)


def test_human_in_control_120x40(snap_compare, policy):
    app = DemoApp(policy.layout, policy=policy, controller="human", metric="count", autoplay=False)

    async def run_before(pilot):
        await _settle(pilot)
        await pilot.press("space", "f", "d", "enter")

    assert snap_compare(app, terminal_size=(120, 40), run_before=run_before)


def test_too_small_80x24(snap_compare, policy):
    app = DemoApp(policy.layout, policy=policy, controller="autonomous", autoplay=False)
    assert snap_compare(app, terminal_size=(80, 24), run_before=_settle)
