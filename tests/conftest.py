"""Fixtures of the whole suite: a private policy cache for every test, the default layout, trained policies,
a folder of pilot sessions."""

from __future__ import annotations

import pytest
from warm_start import warm_start

from core.resources import default_layout_path
from core.sim.budget import resolve_budget
from core.sim.config import Settings, TrainConfig
from core.sim.layout import load_layout
from core.sim.policyfile import train_policy
from tui.cli import main


def pytest_configure(config):
    # In the process that hands tests out to the others (`pytest -n`), before they start: see warm_start.py.
    if getattr(config, "workerinput", None) is None and config.getoption("numprocesses", None):
        warm_start()


@pytest.fixture(autouse=True)
def policy_cache(tmp_path_factory, monkeypatch):
    """An empty policy cache folder of this test's own ($HANDOVER_CACHE): no test reads or writes the user's.

    It lies outside `tmp_path`, so tests that list their `tmp_path` never see it.
    """
    cache = tmp_path_factory.mktemp("cache")
    monkeypatch.setenv("HANDOVER_CACHE", str(cache))
    return cache


@pytest.fixture(scope="session")
def layout():
    """The shipped default layout (the paper's maze)."""
    return load_layout(default_layout_path())


@pytest.fixture(scope="session")
def trained(layout):
    """`trained(seed, episodes)`: a policy on the default layout, trained once per session for each pair.

    Nothing changes a policy once trained, so tests can share one; the same seed trains the same policy anyway.
    """
    policies = {}

    def trained(seed: int, episodes: int):
        if (seed, episodes) not in policies:
            settings, _ = resolve_budget(Settings(train=TrainConfig(episodes=episodes)), layout)
            policies[seed, episodes] = train_policy(layout, seed, settings)
        return policies[seed, episodes]

    return trained


@pytest.fixture(scope="session")
def pilot_dir(tmp_path_factory):
    """A sessions folder of four pilot participants (`handover pilot --seed 3`, short rounds), made once per
    session; tests read it and write elsewhere."""
    cache = tmp_path_factory.mktemp("cache")
    d = tmp_path_factory.mktemp("cli") / "sessions"
    mp = pytest.MonkeyPatch()
    mp.setenv("HANDOVER_CACHE", str(cache))  # never touch the user's policy cache
    try:
        fast = ["--set", "study.round_s=20", "--set", "study.episodes=600"]
        assert main(["pilot", "--participants", "4", "--seed", "3", "--sessions-dir", str(d), *fast]) == 0
    finally:
        mp.undo()
    return d
