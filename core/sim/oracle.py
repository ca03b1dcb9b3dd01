"""Ground truth on the true dynamics: accuracy of a policy and optimal play.

Everything here is vectorised over a batch of environments sharing one layout.
"""

from __future__ import annotations

import numpy as np

from core.sim.world import EnvSpec, World

UNREACHABLE = -1


def terminal_cells(world: World, envs: list[EnvSpec]) -> tuple[np.ndarray, np.ndarray]:
    """Goal and trap cell index per environment (-1: no trap)."""
    goal = np.array([world.cell_index(e.goal) for e in envs], dtype=np.int64)
    trap = np.array([world.cell_index(e.trap) if e.trap is not None else -1 for e in envs], dtype=np.int64)
    return goal, trap


def evaluable_masks(world: World, envs: list[EnvSpec]) -> np.ndarray:
    """(E, S) evaluable states: free cells that are neither goal nor trap."""
    return np.stack([world.evaluable_mask(e) for e in envs])


def rollout_accuracy(world: World, envs: list[EnvSpec], actions: np.ndarray, horizon: int = 30) -> np.ndarray:
    """(E, S) True where the greedy rollout from the state reaches the goal within `horizon` actions.

    A trap, a loop or `horizon` actions without the goal is inaccurate. The
    rollout is deterministic, so one that has not ended after S actions is in
    a loop: the horizon is capped at S, which changes no answer and keeps a
    huge `evaluate.horizon` from running forever.
    """
    goal, trap = terminal_cells(world, envs)
    E, S = actions.shape
    rows = np.arange(E)[:, None]
    cur = np.broadcast_to(np.arange(S), (E, S)).copy()
    start_cell = world.cell_of[None, :]
    alive = (start_cell != goal[:, None]) & (start_cell != trap[:, None])  # a terminal is no start
    reached = np.zeros((E, S), dtype=bool)
    for _ in range(min(horizon, S)):
        nxt = world.next_state[cur, actions[rows, cur]]
        cell = world.cell_of[nxt]
        hit_goal = cell == goal[:, None]
        hit_trap = cell == trap[:, None]
        reached |= alive & hit_goal
        alive &= ~(hit_goal | hit_trap)
        if not alive.any():
            break
        cur = nxt
    return reached


def shortest_paths(world: World, envs: list[EnvSpec]) -> tuple[np.ndarray, np.ndarray]:
    """(E, S) actions to the goal under optimal play (-1: unreachable) and an optimal action.

    With -1 per step and +100 at the goal, the shortest route avoiding the
    trap is optimal for every discount in (0, 1]. Ties go to the lower action
    index (L, R, F).
    """
    goal, trap = terminal_cells(world, envs)
    E, S = len(envs), world.n_states
    cell = world.cell_of[None, :]
    is_goal = cell == goal[:, None]
    is_trap = cell == trap[:, None]
    dist = np.full((E, S), np.inf)
    for _ in range(S + 1):
        # Cost of entering s': 0 more if it is the goal, never if the trap.
        after = np.where(is_goal, 0.0, np.where(is_trap, np.inf, dist))
        cand = 1.0 + after[:, world.next_state]  # (E, S, 3)
        new = cand.min(axis=2)
        new = np.where(is_goal | is_trap, np.inf, new)
        if np.array_equal(new, dist):
            break
        dist = new
    after = np.where(is_goal, 0.0, np.where(is_trap, np.inf, dist))
    cand = 1.0 + after[:, world.next_state]
    optimal = cand.argmin(axis=2)
    out = np.where(np.isfinite(dist), dist, UNREACHABLE).astype(np.int64)
    return out, optimal.astype(np.int64)


def value_iteration(world: World, env: EnvSpec, gamma: float = 0.95, tol: float = 1e-10) -> np.ndarray:
    """(S, 3) optimal Q on the true dynamics (for tests and reference)."""
    reward, terminal = world.reward_table(env)
    q = np.zeros((world.n_states, 3))
    for _ in range(10_000):
        v = q.max(axis=1)
        new = reward + gamma * np.where(terminal, 0.0, v[world.next_state])
        if np.max(np.abs(new - q)) < tol:
            return new
        q = new
    return q
