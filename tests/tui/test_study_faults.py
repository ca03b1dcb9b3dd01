"""The study app meets a full disk or a read-only folder mid-round: it ends with one line and the resume command.

And a layout named like Rich markup (``[/x]``) is shown as text on the start screen.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import pytest
from study_helpers import FakeClock, to_first_round, wait_for

from core.sim.config import Settings, TrainConfig
from core.sim.layout import parse_layout
from core.sim.policyfile import train_policy
from core.study.config import StudyConfig, StudySettings, condition_order
from core.study.session import SessionLog
from tui.screens.start import StartScreen
from tui.study_app import StudyApp

REAL_WRITE, REAL_OPEN = os.write, os.open
MAZE = "name: '[/x][b]'\nstart_heading: E\nmap: |\n  S...\n  ....\n  .#..\n"


@pytest.fixture(scope="module")
def layout():
    return parse_layout(MAZE, "markup.yaml")


@pytest.fixture(scope="module")
def policy(layout):
    return train_policy(layout, 0, Settings(train=TrainConfig(episodes=100)))


def make_app(policy, layout, sessions, clock):
    config = StudyConfig(study=StudySettings(round_s=30.0, episodes=100, layout="markup.yaml"))
    app = StudyApp(config=config, layout=layout, participant="P02", condition_order=condition_order("P02"),
                   sessions_dir=sessions, policy=policy, clock=clock, autotick=False,
                   log_options={"durable": False})
    app.animation_level = "none"
    return app


def inside(fd: int, folder: Path) -> bool:
    try:
        return os.readlink(f"/proc/self/fd/{fd}").startswith(str(folder))
    except OSError:
        return False


async def test_disk_full_mid_round_ends_the_app_with_the_resume_command(policy, layout, tmp_path, monkeypatch):
    clock = FakeClock()
    full = {"on": False}

    def write(fd, data):
        if full["on"] and inside(fd, tmp_path):
            raise OSError(errno.ENOSPC, "No space left on device")
        return REAL_WRITE(fd, data)

    monkeypatch.setattr(os, "write", write)
    app = make_app(policy, layout, tmp_path, clock)
    async with app.run_test(size=(160, 50)) as pilot:
        screen = await to_first_round(pilot)
        journal = tmp_path / "P02.jsonl"
        kept = journal.read_bytes()
        full["on"] = True
        for _ in range(1, 6):
            clock.t += 1.0
            screen.tick()
            await pilot.pause()
        await pilot.pause()
    assert app.return_code == 2
    message = app.exit_message
    assert "\n" not in message and message.startswith(f"handover: error: {journal}: cannot write the session journal")
    assert "free space, then `handover study --resume P02" in message
    assert journal.read_bytes() == kept  # every line before the fault, nothing torn
    assert not (tmp_path / ".P02.lock").exists()
    full["on"] = False
    again = SessionLog.resume(tmp_path, "P02", autosync=False)
    assert again.pending == ("round", 0)  # the cut round is played again
    again.close()


async def test_read_only_folder_at_round_end_ends_the_app_with_one_line(policy, layout, tmp_path, monkeypatch):
    clock = FakeClock()
    readonly = {"on": False}

    def open_(path, flags, mode=0o777, **kw):
        if readonly["on"] and str(path).startswith(str(tmp_path)) and flags & os.O_CREAT:
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return REAL_OPEN(path, flags, mode, **kw)

    monkeypatch.setattr(os, "open", open_)
    app = make_app(policy, layout, tmp_path, clock)
    async with app.run_test(size=(160, 50)) as pilot:
        screen = await to_first_round(pilot)
        readonly["on"] = True
        start = clock.t
        while not screen.engine.finished:
            clock.t += 1.0
            screen.tick()
            await pilot.pause()
            assert clock.t - start <= 40
        for _ in range(5):
            await pilot.pause()
    assert app.return_code == 2
    assert "P02.json: cannot write the session record (Read-only file system)" in app.exit_message
    assert "make the file system writable" in app.exit_message
    kinds = [json.loads(line)["kind"] for line in (tmp_path / "P02.jsonl").read_text().splitlines()]
    assert "round_end" in kinds  # the journal has the whole round


async def test_a_layout_named_like_markup_is_shown_as_text(policy, layout, tmp_path):
    app = make_app(policy, layout, tmp_path, FakeClock())
    async with app.run_test(size=(160, 50)) as pilot:
        screen = await wait_for(pilot, StartScreen)
        text = str(screen.query_one("#start-info").render())
        assert "Layout  [/x][b]; seed 0" in text  # shown as written, not read as markup
        await pilot.press("q")
