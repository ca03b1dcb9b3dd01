"""Snapshots of the demo's main screen at the sizes people use, and of a study round at 80x24.

The clock is stopped and the seeds fixed. Update after an intended change of
the look with `.venv/bin/python -m pytest tests/tui/test_snapshots.py --snapshot-update`,
after looking at each new picture.
"""

from __future__ import annotations

import pytest
from demo_helpers import demo_view
from study_helpers import FakeClock, to_first_round

from core.study.config import StudyConfig, StudySettings
from tui.demo_app import DemoApp
from tui.study_app import StudyApp


async def _settle(pilot):
    await demo_view(pilot)
    for _ in range(4):
        pilot.app.step()
    await pilot.pause()


@pytest.mark.parametrize("size", [(80, 24), (120, 40), (160, 50), (200, 60)], ids=lambda s: f"{s[0]}x{s[1]}")
def test_demo(snap_compare, policy, size):
    app = DemoApp(policy.layout, policy=policy, controller="autonomous", autoplay=False)
    assert snap_compare(app, terminal_size=size, run_before=_settle)


def test_human_in_control_120x40(snap_compare, policy):
    app = DemoApp(policy.layout, policy=policy, controller="human", metric="count", autoplay=False)

    async def run_before(pilot):
        await _settle(pilot)
        await pilot.press("space", "f", "d", "enter")

    assert snap_compare(app, terminal_size=(120, 40), run_before=run_before)


def test_too_small_60x20(snap_compare, policy):
    app = DemoApp(policy.layout, policy=policy, controller="autonomous", autoplay=False)
    assert snap_compare(app, terminal_size=(60, 20), run_before=_settle)


def test_study_round_80x24(snap_compare, policy, tmp_path):
    clock = FakeClock()
    app = StudyApp(config=StudyConfig(study=StudySettings(round_s=60.0, episodes=60)), layout=policy.layout,
                   participant="P01",
                   condition_order=["robot", "human"], sessions_dir=tmp_path, policy=policy, clock=clock,
                   autotick=False, log_options={"durable": False})

    async def run_before(pilot):
        screen = await to_first_round(pilot)
        for t in (1.0, 2.0, 3.0):
            clock.t += 1.0
            screen.tick(t)
        await pilot.press("d", "enter")
        await pilot.pause()

    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)
