"""The round screen's times: keys carry the stamp of their arrival, the round keeps its own schedule.

Headless (Textual's test driver) nothing is written to a terminal, so frames
and bells are not stamped here; `test_timing_pty.py` checks those against a
real pseudo-terminal.
"""

from __future__ import annotations

import json
import time

import pytest
from study_helpers import FakeClock, to_first_round, to_practice
from textual import events
from textual.app import App

from core.sim.config import HandoverConfig
from core.study.config import StudyConfig, StudySettings
from tui.screens.ready import ReadyScreen
from tui.screens.round import RoundScreen
from tui.screens.tlx import ScoreInput, TlxScreen
from tui.study_app import StudyApp
from tui.widgets import SupervisionView


def make_app(policy, layout, tmp_path, *, clock, autotick, order=("human", "robot"), fraction=0.4, **study):
    config = StudyConfig(study=StudySettings(**{"episodes": 60, **study}), handover=HandoverConfig(fraction=fraction))
    app = StudyApp(config=config, layout=layout, participant="P01", condition_order=list(order),
                   sessions_dir=tmp_path, policy=policy, clock=clock, autotick=autotick,
                   log_options={"durable": False})
    app.animation_level = "none"
    return app


def journal(tmp_path) -> list[dict]:
    return [json.loads(line) for line in (tmp_path / "P01.jsonl").read_text().splitlines()]


def round_events(tmp_path, index=0) -> list[dict]:
    return [e["event"] for e in journal(tmp_path) if e.get("kind") == "event" and e.get("round") == index]


async def test_keys_carry_the_time_textual_read_them_not_the_time_they_were_handled(policy, layout, tmp_path):
    app = make_app(policy, layout, tmp_path, clock=time.monotonic, autotick=False, round_s=60)
    async with app.run_test(size=(160, 50)) as pilot:
        screen = await to_first_round(pilot)
        # Four keys read one after the other (as Textual's input thread makes them) and queued before the app
        # gets to any of them: each must reach the engine with its own stamp.
        keys = []
        for key, char in (("space", " "), ("left", None), ("right", None), ("space", " ")):
            keys.append(events.Key(key, char))
            time.sleep(0.002)
        for key in keys:
            app.post_message(key)
        await pilot.pause()
        await pilot.pause()
        events_ = round_events(tmp_path)
    start = next(e for e in events_ if e["type"] == "round_start")
    origin = start["clock"]["monotonic_ns"] / 1e9
    caused = [e for e in events_ if e["type"] in ("take_control", "human_action", "return_control")]
    assert [e["type"] for e in caused] == ["take_control", "human_action", "human_action", "return_control"]
    assert [e["t"] for e in caused] == pytest.approx([k.time - origin for k in keys], abs=2e-6)
    assert screen.engine.stats.human_actions == 2


async def test_the_round_runs_on_its_own_schedule_and_ends_by_itself(policy, layout, tmp_path):
    app = make_app(policy, layout, tmp_path, clock=time.monotonic, autotick=True, round_s=1.0,
                   action_rate_hz=8.0, order=("robot", "human"))
    async with app.run_test(size=(160, 50)) as pilot:
        await to_practice(pilot)
        await pilot.press("n")
        for _ in range(400):  # the round ends without a key or a test tick (a guard, not a timing)
            await pilot.pause(0.01)
            if isinstance(app.screen, ReadyScreen):
                await pilot.press("enter")
            if isinstance(app.screen, TlxScreen):
                break
        assert isinstance(app.screen, TlxScreen)
        entries = journal(tmp_path)
    ev = [e["event"] for e in entries if e.get("kind") == "event" and e.get("round") == 0]
    ticks = [e for e in ev if "t_due" in e and e["type"] in ("robot_action", "round_end")]
    assert ticks and ev[-1]["type"] == "round_end" and ev[-1]["t_due"] == 1.0
    for e in ticks:
        assert e["t"] >= e["t_due"]
        assert round(e["t_due"] * 8, 6) == int(round(e["t_due"] * 8))  # on the robot's 8 Hz grid, not a poll's
    collector = next(e for e in entries if e.get("kind") == "collector")
    assert collector["index"] == 0 and collector["collections"] >= 0 and collector["after_ms"] > 0


async def test_frames_and_bells_written_to_a_terminal_are_journaled_on_their_events(policy, layout, tmp_path,
                                                                                      monkeypatch):
    from tui import terminal_timing

    # A terminal that takes every write at once: the frame after an event, and a bell, go out "now".
    monkeypatch.setattr(terminal_timing, "after_next_frame", lambda app, cb: cb(time.monotonic()) or True)

    def ring(app, cb=None, with_next_frame=False):
        if cb is not None:
            cb(time.monotonic())
        return True

    monkeypatch.setattr(terminal_timing, "ring_bell", ring)
    app = make_app(policy, layout, tmp_path, clock=time.monotonic, autotick=False, round_s=60,
                   order=("robot", "human"), fraction=0.99, alarm_interval_s=0)
    async with app.run_test(size=(160, 50)) as pilot:
        screen = await to_first_round(pilot)
        await pilot.pause()
        await pilot.press("left")  # nearly every state is flagged: the spawn alarmed, this answers it
        await pilot.pause()
        engine_events = list(screen.engine.events)
    alarm = next(e for e in engine_events if e["type"] == "alarm")
    answer = next(e for e in engine_events if e["type"] == "human_action")
    assert alarm["t"] <= alarm["t_bell"] and alarm["t"] <= alarm["t_shown"]
    assert answer["latency_from"] == "bell"
    assert answer["latency_s"] == pytest.approx(answer["t"] - alarm["t_bell"], abs=2e-6)
    logged = [e for e in journal(tmp_path) if e.get("kind") == "event_times"]
    assert any(e.get("t_bell") == alarm["t_bell"] for e in logged)


async def test_the_banner_is_drawn_again_only_when_it_changes(policy, layout, tmp_path, monkeypatch):
    clock = FakeClock()
    app = make_app(policy, layout, tmp_path, clock=clock, autotick=False, round_s=60)
    async with app.run_test(size=(160, 50)) as pilot:
        screen = await to_first_round(pilot)
        banner = screen.query_one("#round-banner")
        updates = []
        monkeypatch.setattr(banner, "update", lambda *a, **k: updates.append(a))
        for step in range(1, 11):
            clock.t += 0.1 * step
            screen.tick()
        assert updates == []  # ten ticks, nothing new to say
        await pilot.press("space")  # taking control changes nothing the banner says: still no redraw
        await pilot.pause()
        assert screen.engine.in_control == "human" and updates == []


async def test_the_practice_starts_one_engine_once(policy, layout, tmp_path):
    app = make_app(policy, layout, tmp_path, clock=FakeClock(), autotick=False, round_s=60)
    async with app.run_test(size=(160, 50)) as pilot:
        practice = await to_practice(pilot)
        await pilot.pause()
        assert app._practice_engines == 1
        assert [e["type"] for e in practice.engine.events].count("round_start") == 1


async def test_a_survey_screen_whose_fields_are_gone_when_it_shows_raises_nothing():
    class Host(App):
        pass

    app = Host()
    async with app.run_test() as pilot:
        screen = TlxScreen(1)
        await app.push_screen(screen)
        await pilot.pause()
        assert isinstance(app.focused, ScoreInput)  # the first scale has the focus
        await screen.query(ScoreInput).remove()  # as when the app is torn down while the screen mounts
        screen.post_message(events.ScreenResume())
        await pilot.pause()
        assert app.return_code is None and app.is_running


async def test_a_signal_mid_round_stops_its_schedule_before_the_log_closes(policy, layout, tmp_path):
    # A robot step falling due between the log's close and the app's end would journal to a closed log.
    clock = FakeClock()
    app = make_app(policy, layout, tmp_path, clock=clock, autotick=False, round_s=60)
    async with app.run_test(size=(160, 50)) as pilot:
        screen = await to_first_round(pilot)
        clock.t += 1.0
        screen.tick()
        steps = len(screen.engine.events)
        app.on_process_signal(15)
        clock.t += 5.0  # ten more robot steps are due
        screen.tick()  # as a timer that fired before the app had ended would
        assert len(screen.engine.events) == steps
    kinds = [line["kind"] for line in journal(tmp_path)]
    assert kinds[-1] == "close" and "event" not in kinds[kinds.index("close"):]


@pytest.mark.parametrize("size", [(80, 24), (120, 40), (160, 50)], ids=["80x24", "120x40", "160x50"])
async def test_the_round_is_arranged_before_its_first_layout(policy, layout, tmp_path, monkeypatch, size):
    # The round screen (and the practice, one of its kind) guesses its view's size: the terminal less the banner
    # and the footer. The view is arranged before it is first laid out; the first resize then finds the same
    # arrangement, and nothing is laid out and drawn again in the round's first moments.
    applied = []
    original = SupervisionView._apply_plan

    def recording(view, plan):
        if isinstance(view.screen, RoundScreen):
            applied.append((view.size.area > 0, plan))
        original(view, plan)

    monkeypatch.setattr(SupervisionView, "_apply_plan", recording)
    app = make_app(policy, layout, tmp_path, clock=FakeClock(), autotick=False, round_s=60)
    async with app.run_test(size=size) as pilot:
        screen = await to_first_round(pilot)
        await pilot.pause()
        final = screen.view.layout_plan
    assert applied[0] == (False, final)  # arranged before the first layout, as it is in the end
    assert all(plan == final for _, plan in applied)
