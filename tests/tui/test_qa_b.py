"""QA regressions found by driving the apps over a terminal (tmux)."""

from __future__ import annotations

import numpy as np
import pytest
from textual.app import App, ComposeResult

from core.study.cards import CardGame
from core.sim.config import Settings, TrainConfig
from core.study.controllers import make_controller
from core.sim.layout import load_layout
from core.sim.policyfile import train_policy
from core.resources import default_layout_path
from core.study.round import RoundConfig, RoundEngine
from tui.widgets import GridView, SupervisionView
from tui.themes import ThemedApp
from tui.widgets.supervision import WIDGETS_TCSS

from study_helpers import FakeClock, to_practice, wait_for

TINY = Settings(train=TrainConfig(episodes=60))


@pytest.fixture(scope="module")
def policy():
    return train_policy(load_layout(default_layout_path()), 3, TINY)


class Host(ThemedApp, App):
    CSS_PATH = [str(WIDGETS_TCSS)]

    def __init__(self, policy, controller):
        super().__init__()
        self.policy = policy
        engine_rng, card_rng = np.random.default_rng(5).spawn(2)
        self.engine = RoundEngine(policy.world(), policy.env, policy.actions, controller, RoundConfig(duration_s=0), engine_rng)
        self.engine.start(0.0)
        self.game = CardGame(8, card_rng, flip_back_s=1.0)

    def compose(self) -> ComposeResult:
        yield SupervisionView(self.engine, self.policy, self.game, lambda: self.engine.t)


@pytest.mark.parametrize("size", [(120, 40), (110, 32), (160, 50)])
async def test_alarm_banner_keeps_act_once_on_narrow_grid(policy, size):
    # At 120x40 the maze is drawn two columns a cell (26 wide): the full
    # banner used to be cut to "⚠ HELP: robot unsure, act", losing the instruction.
    ctl = make_controller("robot", unconfident=policy.evaluable.copy())
    app = Host(policy, ctl)
    async with app.run_test(size=size) as pilot:
        await pilot.pause()
        view = app.query_one(SupervisionView)
        view.step()
        await pilot.pause()
        assert app.engine.alarm_active
        grid = app.query_one(GridView)
        banner = grid.render_line(1).text
        assert "HELP" in banner and "act once" in banner, banner


def test_participant_id_differing_only_in_case_is_refused(tmp_path, capsys, monkeypatch):
    # P07 played; the experimenter types p07: on Linux that used to start a
    # second session for participant 7 (on macOS it is the very same file).
    from core.study.session import SessionLog
    from core.study.config import StudyConfig
    from tui.cli import main

    monkeypatch.setenv("HANDOVER_CACHE", str(tmp_path / "cache"))
    log = SessionLog.create(tmp_path, "P07", StudyConfig(), load_layout(default_layout_path()),
                            {"sha256": "0" * 64, "seed": 0, "episodes": 9000}, ["robot", "human"], durable=False)
    log.close()
    assert main(["study", "--participant", "p07", "--sessions-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "differs from p07 only in case" in err[0] and "--resume P07" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["P07.json", "P07.jsonl"]


def test_study_config_with_a_setting_twice_is_one_line_error(tmp_path, capsys, monkeypatch):
    from tui.cli import main

    monkeypatch.setenv("HANDOVER_CACHE", str(tmp_path / "cache"))
    cfg = tmp_path / "dup.yaml"
    cfg.write_text("round_s: 10\npractice_s: 0\nround_s: 20\n")
    sessions = tmp_path / "sessions"
    assert main(["study", "--participant", "P11", "--config", str(cfg), "--sessions-dir", str(sessions)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"handover: error: {cfg}:3: duplicate setting 'round_s' (first on line 1)"]
    assert not sessions.exists()


async def test_timed_practice_is_not_announced_as_untimed(tmp_path, monkeypatch):
    # practice_s: 5 used to be introduced as "a practice without a time limit"
    # and bannered "(no time limit ...)" while the status bar counted down.
    from textual.widgets import Static

    from core.study.config import StudyConfig, condition_order
    from tui.screens.onboarding import PAGES, OnboardingScreen, PracticeScreen
    from tui.screens.start import StartScreen
    from tui.study_app import StudyApp

    monkeypatch.setenv("HANDOVER_CACHE", str(tmp_path / "cache"))
    layout = load_layout(default_layout_path())
    policy = train_policy(layout, 0, Settings(train=TrainConfig(episodes=60)))
    app = StudyApp(config=StudyConfig(round_s=2.0, practice_s=5.0, episodes=60), layout=layout, participant="P03",
                   condition_order=condition_order("P03"), sessions_dir=tmp_path, policy=policy,
                   clock=lambda: 1000.0, autotick=False, log_options={"durable": False})
    async with app.run_test(size=(160, 50)) as pilot:
        for _ in range(50):
            await pilot.pause()
            if isinstance(app.screen, StartScreen) and app.screen.ready:
                break
        await pilot.press("enter")
        for _ in range(len(PAGES) - 1):
            await pilot.press("enter")
        await pilot.pause()
        assert isinstance(app.screen, OnboardingScreen)
        page = str(app.screen.query_one("#onboarding-page", Static).render())
        assert "practice of 5 seconds" in page and "without a time limit" not in page
        robot_page = PAGES[1][1]
        assert "◆ has an arrow" not in robot_page
        await pilot.press("enter")
        for _ in range(50):
            await pilot.pause()
            if isinstance(app.screen, PracticeScreen):
                break
        banner = app.screen._banner_text()
        assert "5 s" in banner and "no time limit" not in banner


async def test_tlx_submit_keeps_the_out_of_range_message():
    # 150 typed, then Ctrl+S: the field's "Enter a whole number" hint used to be
    # replaced by "Please answer this scale", as if nothing had been typed.
    from tui.screens.tlx import TlxScale, TlxScreen

    class FormHost(App):
        CSS_PATH = ["../../tui/study.tcss"]

        def on_mount(self) -> None:
            self.push_screen(TlxScreen(1))

    app = FormHost()
    async with app.run_test(size=(120, 40)) as pilot:
        await pilot.pause()
        await pilot.press("1", "5", "0")
        await pilot.press("ctrl+s")
        await pilot.pause()
        screen = app.screen
        mental = screen.query_one("#tlx-mental", TlxScale)
        physical = screen.query_one("#tlx-physical", TlxScale)
        assert "whole number from 0 to 100" in str(mental.query_one(".tlx-error").render())
        assert "Please answer" in str(physical.query_one(".tlx-error").render())
        assert "Not a whole number from 0 to 100: Mental demand." in screen.error


async def test_round_clock_holds_while_the_terminal_is_too_small(tmp_path, monkeypatch):
    # Shrinking the terminal mid-round hid the round behind "terminal too
    # small" while its clock, the robot and the alarms ran on unseen.
    from textual.widgets import Static

    from core.study.config import StudyConfig
    from tui.screens.round import RoundScreen
    from tui.study_app import StudyApp

    clock = FakeClock()
    monkeypatch.setenv("HANDOVER_CACHE", str(tmp_path / "cache"))
    layout = load_layout(default_layout_path())
    policy = train_policy(layout, 0, Settings(train=TrainConfig(episodes=60)))
    app = StudyApp(config=StudyConfig(round_s=10.0, episodes=60), layout=layout, participant="P04",
                   condition_order=["human", "robot"], sessions_dir=tmp_path, policy=policy,
                   clock=clock, autotick=False, log_options={"durable": False})
    async with app.run_test(size=(160, 50)) as pilot:
        await to_practice(pilot)
        await pilot.press("n")  # end the practice
        screen = await wait_for(pilot, RoundScreen)
        assert type(screen) is RoundScreen
        clock.t += 2.0
        screen.tick()
        assert screen.engine.t == 2.0
        await pilot.resize_terminal(60, 20)
        await pilot.pause()
        assert screen.view.too_small
        actions = screen.engine.stats.robot_actions
        for _ in range(5):
            clock.t += 1.0
            screen.tick()
        assert screen.engine.t == 2.0 and screen.engine.stats.robot_actions == actions
        assert "too small" in str(screen.query_one("#round-banner", Static).render())
        await pilot.resize_terminal(160, 50)
        await pilot.pause()
        clock.t += 1.0
        screen.tick()
        assert screen.engine.t == 3.0 and screen.holds == 1
    kinds = [line.split('"kind":"')[1].split('"')[0] for line in (tmp_path / "P04.jsonl").read_text().splitlines()]
    assert "round_hold" in kinds and "round_hold_end" in kinds


async def test_round_banner_wraps_instead_of_cutting_the_keys_off(tmp_path, monkeypatch):
    # --no-heatmap at 80x24: the practice banner was one line, cut after
    # "c: switch condition) ·", so the condition's keys were never shown.
    from textual.widgets import Static

    from core.study.config import StudyConfig
    from tui.study_app import StudyApp

    monkeypatch.setenv("HANDOVER_CACHE", str(tmp_path / "cache"))
    layout = load_layout(default_layout_path())
    policy = train_policy(layout, 0, Settings(train=TrainConfig(episodes=60)))
    app = StudyApp(config=StudyConfig(round_s=2.0, episodes=60), layout=layout, participant="P06",
                   condition_order=["human", "robot"], sessions_dir=tmp_path, policy=policy, show_heatmap=False,
                   clock=lambda: 1000.0, autotick=False, log_options={"durable": False})
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await to_practice(pilot)
        banner = screen.query_one("#round-banner", Static)
        assert banner.size.height >= 2
        assert not screen.view.too_small
        assert "hands it back" in str(banner.render())
