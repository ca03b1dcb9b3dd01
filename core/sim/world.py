"""Grid dynamics as integer states and transition tables built once per layout.

State ``s = (row * cols + col) * 8 + heading`` (SPEC 1). Actions are
0=L (turn left 45 degrees), 1=R (turn right 45 degrees), 2=F (forward).
The goal and the trap differ per environment; the table does not: terminals
are applied by the caller from the environment's goal and trap cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.sim.layout import DCOL, DROW, Layout, reachable

ACTIONS = ("L", "R", "F")
"""Action letters; the index is the action number."""
L, R, F = 0, 1, 2
N_HEADINGS = 8

REWARD_GOAL = 100.0
REWARD_TRAP = -100.0
REWARD_STEP = -1.0


@dataclass(frozen=True)
class EnvSpec:
    """One environment of a layout: where the goal and the trap are."""

    goal: tuple[int, int]
    """(row, col) of the tennis ball."""
    trap: tuple[int, int] | None
    """(row, col) of the trap, or None for a layout without one."""


class World:
    """Transition table of a layout; shared by every environment drawn on it."""

    def __init__(self, layout: Layout):
        self.layout = layout
        self.rows, self.cols = layout.rows, layout.cols
        self.n_cells = self.rows * self.cols
        self.n_states = self.n_cells * N_HEADINGS
        s = np.arange(self.n_states)
        self.cell_of = (s // N_HEADINGS).astype(np.int64)
        """Cell index of every state."""
        self.heading_of = (s % N_HEADINGS).astype(np.int64)
        """Heading of every state."""
        self.free = np.array(
            [[layout.is_free(r, c) for c in range(self.cols)] for r in range(self.rows)], dtype=bool
        ).reshape(-1)
        """Free-cell mask, by cell index."""
        self.next_state = self._build_table()
        """next_state[s, a] for every state and action (ignoring terminals)."""

    def _build_table(self) -> np.ndarray:
        table = np.empty((self.n_states, 3), dtype=np.int64)
        row = self.cell_of // self.cols
        col = self.cell_of % self.cols
        h = self.heading_of
        table[:, L] = self.cell_of * N_HEADINGS + (h - 1) % N_HEADINGS
        table[:, R] = self.cell_of * N_HEADINGS + (h + 1) % N_HEADINGS
        nr = row + np.asarray(DROW)[h]
        nc = col + np.asarray(DCOL)[h]
        inside = (nr >= 0) & (nr < self.rows) & (nc >= 0) & (nc < self.cols)
        target = np.where(inside, nr * self.cols + nc, 0)
        ok = inside & self.free[target]
        table[:, F] = np.where(ok, target * N_HEADINGS + h, np.arange(self.n_states))
        return table

    def cell_index(self, cell: tuple[int, int]) -> int:
        """Cell index of (row, col)."""
        return cell[0] * self.cols + cell[1]

    def state(self, row: int, col: int, heading: int) -> int:
        """State index of a pose."""
        return (row * self.cols + col) * N_HEADINGS + heading

    def pose(self, state: int) -> tuple[int, int, int]:
        """(row, col, heading) of a state."""
        cell, heading = divmod(int(state), N_HEADINGS)
        return cell // self.cols, cell % self.cols, heading

    def evaluable_mask(self, env: EnvSpec) -> np.ndarray:
        """States on free cells that are neither goal nor trap (SPEC 3)."""
        cells = self.free.copy()
        cells[self.cell_index(env.goal)] = False
        if env.trap is not None:
            cells[self.cell_index(env.trap)] = False
        return cells[self.cell_of]

    def step(self, env: EnvSpec, state: int, action: int) -> tuple[int, float, bool, str]:
        """One action in one environment: (next state, reward, done, outcome).

        outcome is "goal", "trap" or "move".
        """
        nxt = int(self.next_state[state, action])
        cell = int(self.cell_of[nxt])
        if cell == self.cell_index(env.goal):
            return nxt, REWARD_GOAL, True, "goal"
        if env.trap is not None and cell == self.cell_index(env.trap):
            return nxt, REWARD_TRAP, True, "trap"
        return nxt, REWARD_STEP, False, "move"


def draw_envs(layout: Layout, n: int, rng: np.random.Generator, max_tries: int = 10_000) -> list[EnvSpec]:
    """Draw n environments: the layout's fixed goal/trap, random ones otherwise.

    Goal, trap and start are distinct free cells, and a draw is kept only if
    the goal can be reached from the start without entering the trap (SPEC 1).
    """
    free = [c for c in layout.free_cells if c != layout.start]
    envs: list[EnvSpec] = []
    tries = 0
    while len(envs) < n:
        tries += 1
        if tries > max_tries * max(n, 1):
            raise RuntimeError(f"{layout.source}: could not draw a goal and trap with the goal reachable")
        goal = layout.goal
        if goal is None:
            pool = [c for c in free if c != layout.trap]
            goal = pool[int(rng.integers(len(pool)))]
        trap = layout.trap
        if trap is None:
            pool = [c for c in free if c != goal]
            trap = pool[int(rng.integers(len(pool)))]
        if reachable(layout, layout.start, goal, trap):
            envs.append(EnvSpec(goal=goal, trap=trap))
    return envs
