"""The budget rule: `train.episodes: auto` and `evaluate.horizon: auto` scale with the maze (docs/method.md, "Larger worlds").

The paper's budget (9,000 episodes, a 30-action horizon) was made for its
5 x 12 maze. On a larger maze the routes are longer, so the same horizon
calls a correct action "inaccurate" because the goal is simply far, and the
same episodes leave most states untrained. The rule scales both from the
paper's maze by two measured properties of the layout:

* d, the length (in forward moves, 8 neighbours) of the longest shortest
  route between free cells, estimated by a double sweep of breadth-first
  search (exact on trees, a lower bound otherwise; deterministic);
* n, the number of free cells.

    horizon  = ceil(HORIZON_PAPER * d / D_PAPER)
    episodes = ceil(EPISODES_PAPER * (n / N_PAPER) * (d / D_PAPER) ** EPISODE_EXPONENT)

On the paper's maze both give the paper's numbers exactly.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

from core.sim.config import AUTO, MAX_EPISODES, Settings
from core.sim.layout import DCOL, DROW, Layout

HORIZON_PAPER = 30
EPISODES_PAPER = 9000
D_PAPER = 11
"""d of the paper's 5 x 12 maze (layouts/default.yaml)."""
N_PAPER = 54
"""Free cells of the paper's maze."""
EPISODE_EXPONENT = 1.0
"""How much more training a longer route needs, beyond one episode per extra free cell's worth."""


@dataclass(frozen=True)
class Budget:
    """What the rule measured and what it set."""

    diameter: int
    """d: the longest shortest route between free cells (double-sweep estimate)."""
    free_cells: int
    """n: free cells of the layout."""
    episodes: int
    """Episodes the rule gives."""
    horizon: int
    """Accuracy horizon the rule gives."""
    auto: tuple[str, ...]
    """Settings that were `auto` and were set by the rule."""

    def to_dict(self) -> dict:
        return {"diameter": self.diameter, "free_cells": self.free_cells, "episodes": self.episodes,
                "horizon": self.horizon, "auto": list(self.auto)}


def _farthest(layout: Layout, src: tuple[int, int]) -> tuple[tuple[int, int], int]:
    dist = {src: 0}
    queue = deque([src])
    far = src
    while queue:
        cur = queue.popleft()
        if dist[cur] > dist[far]:
            far = cur
        r, c = cur
        for dr, dc in zip(DROW, DCOL):
            nxt = (r + dr, c + dc)
            if nxt not in dist and layout.is_free(*nxt):
                dist[nxt] = dist[cur] + 1
                queue.append(nxt)
    return far, dist[far]


def route_diameter(layout: Layout) -> int:
    """Double-sweep estimate of the longest shortest route between free cells (forward moves)."""
    a, _ = _farthest(layout, layout.start)
    _, d = _farthest(layout, a)
    return max(d, 1)


def budget_for(layout: Layout) -> tuple[int, int, int, int]:
    """(episodes, horizon, d, n) the rule gives a layout."""
    d = route_diameter(layout)
    n = len(layout.free_cells)
    horizon = math.ceil(HORIZON_PAPER * d / D_PAPER - 1e-9)
    episodes = math.ceil(EPISODES_PAPER * (n / N_PAPER) * (d / D_PAPER) ** EPISODE_EXPONENT - 1e-9)
    return min(max(episodes, 1), MAX_EPISODES), max(horizon, 1), d, n


def resolve_budget(settings: Settings, layout: Layout) -> tuple[Settings, Budget | None]:
    """Settings with `auto` replaced by the rule's numbers, and what the rule saw (None if nothing was auto)."""
    auto = tuple(key for key, value in (("train.episodes", settings.train.episodes),
                                        ("evaluate.horizon", settings.evaluate.horizon)) if value == AUTO)
    if not auto:
        return settings, None
    episodes, horizon, d, n = budget_for(layout)
    train, ev = settings.train, settings.evaluate
    if train.episodes == AUTO:
        train = replace(train, episodes=episodes)
    if ev.horizon == AUTO:
        ev = replace(ev, horizon=horizon)
    out = replace(settings, train=train, evaluate=ev)
    return out, Budget(d, n, out.train.episodes, out.evaluate.horizon, auto)
