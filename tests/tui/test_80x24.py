"""The smallest supported terminal (80x24) and 120x40, as a user sees them: every key the footer
offers on screen, the alarm toast clear of the status counters."""

from __future__ import annotations

import pytest
from demo_helpers import demo_view
from study_helpers import FakeClock, to_first_round, to_practice, wait_for
from textual.widgets import Footer
from textual.widgets._footer import FooterKey, FooterLabel

from core.sim.config import HandoverConfig
from core.study.config import StudyConfig, StudySettings
from tui.demo_app import DemoApp
from tui.screens.round import RoundScreen
from tui.study_app import StudyApp
from tui.widgets import StatusBar


async def footer_items(pilot):
    """The footer's keys and labels once it has drawn them (it composes after the bindings settle)."""
    footer = pilot.app.screen.query_one(Footer)
    for _ in range(50):
        keys = list(footer.query(FooterKey))
        if keys and all(k.region.width for k in keys):
            return keys, list(footer.query(FooterLabel))
        await pilot.pause(0.02)
    raise AssertionError("the footer never showed its keys")


def offered(screen) -> set[str]:
    """The actions of the bindings the screen offers in its footer (shown, active)."""
    return {b.binding.action for b in screen.active_bindings.values() if b.binding.show and b.enabled}


def all_on_screen(items, width: int) -> bool:
    return all(0 <= item.region.x and item.region.right <= width and item.region.width > 0 for item in items)


async def visible_toasts_clear_of_the_status(pilot, status_bar):
    """Wait for the toasts on screen; none may cover the status line."""
    for _ in range(250):  # up to 5 s on a loaded machine; it stops as soon as a toast is laid out
        await pilot.pause(0.02)
        toasts = [t for t in pilot.app.screen.query("Toast") if t.region.width]
        if toasts:
            break
    assert toasts, "the alarm shows no toast"
    status = status_bar.region
    assert status.width and all(not t.region.overlaps(status) for t in toasts), ([t.region for t in toasts], status)


@pytest.mark.parametrize("size", [(80, 24), (120, 40)], ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("controller", ["robot", "human", "teleop"])
async def test_every_key_the_demo_offers_is_on_screen(policy, layout, controller, size):
    app = DemoApp(layout, policy=policy, controller=controller, autoplay=False)
    async with app.run_test(size=size) as pilot:
        view = await demo_view(pilot)
        keys, labels = await footer_items(pilot)
        assert all_on_screen(keys + labels, size[0]), [(k.key_display, k.region) for k in keys]
        assert {k.action for k in keys} == offered(app.screen)
        assert {"quit", "pause", "step", "learn", "cycle_metric", "robot('L')", "card_flip"} <= {k.action for k in keys}
        assert ("hand_over" in {k.action for k in keys}) == (controller == "human")
        # The heading key is offered where it acts: in the title of the maps, whenever fewer than eight show.
        assert view.heading_keys == (size == (80, 24))
        assert ("h: pin" in view.heatmap.line_text()[0]) == view.heading_keys


async def test_every_key_of_a_study_round_is_on_screen_at_80x24(policy, tmp_path):
    app = StudyApp(config=StudyConfig(study=StudySettings(round_s=60.0, episodes=60)), layout=policy.layout,
                   participant="P01", condition_order=["human", "robot"], sessions_dir=tmp_path, policy=policy,
                   clock=FakeClock(), autotick=False, log_options={"durable": False})
    async with app.run_test(size=(80, 24)) as pilot:
        await to_practice(pilot)
        keys, labels = await footer_items(pilot)
        assert all_on_screen(keys + labels, 80)
        assert {"end_practice", "switch_condition", "hand_over"} <= {k.action for k in keys} == offered(app.screen)
        await pilot.press("n")
        await wait_for(pilot, RoundScreen)
        keys, labels = await footer_items(pilot)
        assert all_on_screen(keys + labels, 80) and {k.action for k in keys} == offered(app.screen)


async def test_the_alarm_toast_leaves_the_status_counters_visible_at_80x24(policy, layout):
    app = DemoApp(layout, policy=policy, controller="robot", fraction=0.9, autoplay=False)
    async with app.run_test(size=(80, 24), notifications=True) as pilot:
        view = await demo_view(pilot)
        for _ in range(200):
            if app.engine.alarm_active:
                break
            app.step()
        assert app.engine.alarm_active
        await visible_toasts_clear_of_the_status(pilot, view.query_one(StatusBar))


async def test_the_study_alarm_toast_leaves_the_status_counters_visible_at_80x24(policy, tmp_path):
    clock = FakeClock()
    config = StudyConfig(study=StudySettings(round_s=60.0, episodes=60), handover=HandoverConfig(fraction=0.9))
    app = StudyApp(config=config, layout=policy.layout, participant="P01", condition_order=["robot", "human"],
                   sessions_dir=tmp_path, policy=policy, clock=clock, autotick=False, log_options={"durable": False})
    async with app.run_test(size=(80, 24), notifications=True) as pilot:
        screen = await to_first_round(pilot)
        for _ in range(60):
            if screen.engine.alarm_active:
                break
            clock.t += 0.5
            screen.tick()
        assert screen.engine.alarm_active and app.alarms_rung
        await visible_toasts_clear_of_the_status(pilot, screen.query_one(StatusBar))


@pytest.mark.parametrize("size", [(80, 24), (160, 50)], ids=lambda s: f"{s[0]}x{s[1]}")
async def test_the_maps_legend_names_the_goal_and_the_trap_as_the_maze_header_does(policy, layout, size):
    app = DemoApp(layout, policy=policy, controller="robot", autoplay=False)
    async with app.run_test(size=size) as pilot:
        view = await demo_view(pilot)
        legend = view.heatmap.line_text()[-1]
        assert "◆" in legend and "● " in legend and "goal" in legend and "✖ " in legend and "trap" in legend, legend
        assert "● goal  ✖ trap" in view.grid.line_text()[1]  # the maze header, in the same words
