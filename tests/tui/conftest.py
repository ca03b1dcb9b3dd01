"""Fixtures of the app tests."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def policy(trained):
    # A tiny training run: the apps and widgets only need the arrays' shapes and ranks.
    return trained(seed=3, episodes=60)
