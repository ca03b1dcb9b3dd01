"""The paper's simulation evaluation (Section III-C..E; docs/method.md, "The handover trigger")."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from core import __version__
from core.sim.config import Settings, settings_to_dict
from core.sim.layout import Layout
from core.sim.metrics import METRICS, compute_scores, greedy_actions
from core.sim.oracle import evaluable_masks, rollout_accuracy, shortest_paths, terminal_cells
from core.sim.train import train_batch, table_bytes
from core.sim.trigger import flag_unconfident
from core.sim.world import EnvSpec, World, draw_envs

RESULTS_SCHEMA = 1
CHUNK_BYTES = 256 * 1024 * 1024  # training tables per batch; evaluation temporaries come on top

PAPER = {
    "source": "Fig. 5 and Section III-E of the paper; '-' where the text gives no number",
    "policy_accuracy": 0.918,
    "autonomy": 0.968,
    "metrics": {
        "hucb": {"tnr": 0.827, "tpr": 0.909, "f1": 0.944},
        "choice_difficulty": {"tnr": 0.673},
        "gaussian_choice_difficulty": {"tnr": 0.289},
        "count": {},
    },
    "ranking_tnr": ["hucb", "choice_difficulty", "gaussian_choice_difficulty", "count"],
}
"""The paper's reported figures, for side-by-side tables."""

Progress = Callable[[str, int, int], None]
"""progress(stage, done, total)."""


def confusion(accurate: np.ndarray, flagged: np.ndarray, evaluable: np.ndarray) -> dict[str, np.ndarray]:
    """Per-environment counts. Positive = accurate action; predicted positive = confident."""
    confident = ~flagged & evaluable
    unconf = flagged & evaluable
    acc = accurate & evaluable
    inacc = ~accurate & evaluable
    return {
        "tp": (acc & confident).sum(axis=1),
        "fn": (acc & unconf).sum(axis=1),
        "tn": (inacc & unconf).sum(axis=1),
        "fp": (inacc & confident).sum(axis=1),
    }


def _ratio(num, den):
    num, den = np.asarray(num, float), np.asarray(den, float)
    return np.divide(num, den, out=np.full(np.broadcast(num, den).shape, np.nan), where=den > 0)


def rates(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """TPR, TNR, precision and F1 (NaN where undefined)."""
    tpr = _ratio(c["tp"], c["tp"] + c["fn"])
    tnr = _ratio(c["tn"], c["tn"] + c["fp"])
    precision = _ratio(c["tp"], c["tp"] + c["fp"])
    f1 = _ratio(2 * precision * tpr, precision + tpr)
    return {"tpr": tpr, "tnr": tnr, "precision": precision, "f1": f1}


def auroc(scores: np.ndarray, accurate: np.ndarray, evaluable: np.ndarray) -> np.ndarray:
    """Per-environment area under the ROC curve of score for 'accurate' (ties count half).

    NaN for an environment whose evaluable states are all accurate (or all not).
    """
    out = np.full(scores.shape[0], np.nan)
    for e in range(scores.shape[0]):
        s = scores[e, evaluable[e]]
        y = accurate[e, evaluable[e]]
        n_pos, n_neg = int(y.sum()), int((~y).sum())
        if n_pos == 0 or n_neg == 0:
            continue
        out[e] = (_midranks(s)[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg)
    return out


def _midranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks with ties given their average rank (-inf and +inf allowed)."""
    order = np.argsort(x, kind="stable")
    sx = x[order]
    ranks = np.empty(len(x))
    boundaries = np.flatnonzero(np.r_[True, sx[1:] != sx[:-1], True])
    for lo, hi in zip(boundaries[:-1], boundaries[1:]):
        ranks[order[lo:hi]] = (lo + 1 + hi) / 2
    return ranks


def autonomy_rollouts(world: World, envs: list[EnvSpec], actions: np.ndarray, flagged: np.ndarray,
                      optimal: np.ndarray, evaluable: np.ndarray, n_starts: int, max_steps: int,
                      rng: np.random.Generator, starts: np.ndarray | None = None,
                      supervisor: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                      record: bool = False) -> dict[str, np.ndarray]:
    """Supervised rollouts (the autonomy fraction): the robot acts unless its state is flagged,
    where a simulated supervisor gives the optimal action.

    starts (E, n_starts), when given, are the start states (see
    draw_autonomy_starts); otherwise they are drawn from rng here.
    supervisor(envs, states) -> actions, when given, answers instead of the
    optimal action (e.g. a fallible or a random supervisor); it gets flat
    arrays of every running rollout's environment index and state at each
    step, and its answers count where the state is flagged.
    record: also return every handover as flat arrays ``label_env``,
    ``label_state``, ``label_action`` (the human's action) and ``label_next``.

    Returns per-environment robot actions, human actions and goals reached.
    """
    E = len(envs)
    goal, trap = terminal_cells(world, envs)
    robot = np.zeros(E, dtype=np.int64)
    human = np.zeros(E, dtype=np.int64)
    goals = np.zeros(E, dtype=np.int64)
    if n_starts == 0:
        empty = np.zeros(0, dtype=np.int64)
        labels = {k: empty for k in ("label_env", "label_state", "label_action", "label_next")} if record else {}
        return {"robot": robot, "human": human, "goals": goals, **labels}
    if starts is None:
        starts = np.empty((E, n_starts), dtype=np.int64)
        for e in range(E):
            states = np.flatnonzero(evaluable[e])
            starts[e] = states[rng.integers(0, len(states), size=n_starts)]
    starts = np.asarray(starts, dtype=np.int64)
    # Flat arrays of the rollouts still running (environment, state): a
    # rollout that ends leaves them, so later steps cost what is left.
    env = np.repeat(np.arange(E), starts.shape[1])
    cur = starts.reshape(-1)
    labels: list[tuple[np.ndarray, ...]] = []
    for _ in range(max_steps):
        ask = flagged[env, cur]
        answer = optimal[env, cur] if supervisor is None else supervisor(env, cur)
        a = np.where(ask, answer, actions[env, cur])
        human += np.bincount(env[ask], minlength=E)
        robot += np.bincount(env[~ask], minlength=E)
        nxt = world.next_state[cur, a]
        if record:
            labels.append((env[ask], cur[ask], a[ask], nxt[ask]))
        cell = world.cell_of[nxt]
        hit_goal = cell == goal[env]
        goals += np.bincount(env[hit_goal], minlength=E)
        going = ~(hit_goal | (cell == trap[env]))
        env, cur = env[going], nxt[going]
        if not len(env):
            break
    out = {"robot": robot, "human": human, "goals": goals}
    if record:
        parts = list(zip(*labels)) if labels else [[np.zeros(0, np.int64)]] * 4
        for key, chunks in zip(("label_env", "label_state", "label_action", "label_next"), parts):
            out[key] = np.concatenate([np.asarray(c, dtype=np.int64) for c in chunks])
    return out


def draw_autonomy_starts(world: World, envs: list[EnvSpec], n_starts: int,
                         rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Start states of the supervised rollouts, per metric (E, n_starts), for the whole run.

    Drawn up front in one fixed order (metric by metric, environment by
    environment) so that the autonomy figures do not depend on how the
    environments are batched (evaluate.chunk, or the automatic batch size of a
    large layout).
    """
    dtype = np.int32 if world.n_states < 2**31 else np.int64
    out: dict[str, np.ndarray] = {}
    if n_starts == 0:
        return out
    states = [np.flatnonzero(world.evaluable_mask(e)) for e in envs]
    for name in METRICS:
        starts = np.empty((len(envs), n_starts), dtype=dtype)
        for e, st in enumerate(states):
            starts[e] = st[rng.integers(0, len(st), size=n_starts)]
        out[name] = starts
    return out


def _nanmean(x) -> float | None:
    x = np.asarray(x, float)
    x = x[~np.isnan(x)]
    return float(x.mean()) if len(x) else None


def chunk_size(world: World, settings: Settings) -> int:
    if settings.evaluate.chunk:
        return settings.evaluate.chunk
    return max(1, CHUNK_BYTES // max(1, table_bytes(world, settings, 1)))


def run_evaluation(layout: Layout, settings: Settings, progress: Progress | None = None) -> dict:
    """Train settings.evaluate.envs environments and score the four triggers.

    Returns the results document (schema 1) described in the README.
    """
    t_wall = time.perf_counter()
    ev = settings.evaluate
    world = World(layout)
    master = np.random.default_rng(ev.seed)
    env_rng, train_rng, metric_rng, auto_rng = master.spawn(4)
    envs = draw_envs(layout, ev.envs, env_rng)
    per_env: dict[str, dict[str, list]] = {m: {} for m in METRICS}
    accuracy: list[np.ndarray] = []
    steps = 0
    train_seconds = 0.0
    total_eps = ev.envs * settings.train.episodes
    size = chunk_size(world, settings)
    starts = draw_autonomy_starts(world, envs, ev.autonomy_starts, auto_rng)
    for lo in range(0, len(envs), size):
        batch = envs[lo:lo + size]

        def train_progress(done, total, _lo=lo):
            if progress:
                progress("train", _lo * settings.train.episodes + done, total_eps)

        t0 = time.perf_counter()
        tables = train_batch(world, batch, settings, train_rng, progress=train_progress)
        train_seconds += time.perf_counter() - t0
        steps += tables.steps
        chunk = evaluate_tables(world, batch, tables, settings, metric_rng, auto_rng,
                                {name: st[lo:lo + size] for name, st in starts.items()})
        accuracy.append(chunk["accuracy"])
        for name, values in chunk["metrics"].items():
            for key, arr in values.items():
                per_env[name].setdefault(key, []).append(arr)
        if progress:
            progress("evaluate", lo + len(batch), len(envs))
    joined = {m: {k: np.concatenate(v) for k, v in d.items()} for m, d in per_env.items()}
    return build_results(layout, settings, np.concatenate(accuracy), joined, steps, train_seconds,
                         time.perf_counter() - t_wall)


def evaluate_tables(world: World, envs: list[EnvSpec], tables, settings: Settings,
                    metric_rng: np.random.Generator, auto_rng: np.random.Generator,
                    starts: dict[str, np.ndarray] | None = None) -> dict:
    """Per-environment accuracy and, per metric, confusion counts, AUROC, sweep and autonomy.

    starts: per metric, the autonomy rollouts' start states of these
    environments (draw_autonomy_starts); drawn from auto_rng when None.
    """
    ev = settings.evaluate
    actions = greedy_actions(tables.q)
    evaluable = evaluable_masks(world, envs)
    accurate = rollout_accuracy(world, envs, actions, ev.horizon)
    _, optimal = shortest_paths(world, envs)
    acc = (accurate & evaluable).sum(axis=1) / evaluable.sum(axis=1)
    scores = compute_scores(tables, settings, metric_rng)
    out: dict[str, dict[str, np.ndarray]] = {}
    for name, sc in scores.items():
        flagged = flag_unconfident(sc, evaluable, settings.handover.fraction)
        c = confusion(accurate, flagged, evaluable)
        auto = autonomy_rollouts(world, envs, actions, flagged, optimal, evaluable,
                                 ev.autonomy_starts, ev.autonomy_max_steps, auto_rng,
                                 None if starts is None else starts.get(name))
        entry = dict(c)
        entry["auroc"] = auroc(sc, accurate, evaluable)
        entry["robot_actions"] = auto["robot"]
        entry["human_actions"] = auto["human"]
        entry["goals"] = auto["goals"]
        for f in ev.sweep:
            r = rates(confusion(accurate, flag_unconfident(sc, evaluable, f), evaluable))
            entry[f"sweep_tpr_{f}"] = r["tpr"]
            entry[f"sweep_tnr_{f}"] = r["tnr"]
        out[name] = entry
    return {"accuracy": acc, "metrics": out}


def build_results(layout: Layout, settings: Settings, accuracy: np.ndarray, per_env: dict, steps: int,
                  train_seconds: float, wall_seconds: float) -> dict:
    config = settings_to_dict(settings)
    config.update(envs=settings.evaluate.envs, episodes=settings.train.episodes, seed=settings.evaluate.seed)
    metrics = {}
    for name, d in per_env.items():
        r = rates(d)
        pooled_counts = {k: int(d[k].sum()) for k in ("tp", "fp", "tn", "fn")}
        pooled = {k: (None if np.isnan(v) else float(v)) for k, v in rates(pooled_counts).items()}
        total = d["robot_actions"] + d["human_actions"]
        autonomy = _ratio(d["robot_actions"], total)
        metrics[name] = {
            "tpr": _nanmean(r["tpr"]),
            "tnr": _nanmean(r["tnr"]),
            "precision": _nanmean(r["precision"]),
            "f1": _nanmean(r["f1"]),
            "autonomy": _nanmean(autonomy),
            "auroc": _nanmean(d["auroc"]),
            "envs_without_inaccurate": int(((d["tn"] + d["fp"]) == 0).sum()),
            "pooled": {**pooled_counts, **pooled},
            "supervised_goal_rate": float(d["goals"].sum() / max(1, settings.evaluate.autonomy_starts * len(accuracy))),
            "sweep": [
                {"fraction": f, "tpr": _nanmean(d[f"sweep_tpr_{f}"]), "tnr": _nanmean(d[f"sweep_tnr_{f}"])}
                for f in settings.evaluate.sweep
            ],
        }
    return {
        "schema": RESULTS_SCHEMA,
        "app_version": __version__,
        "layout": layout.name,
        "layout_map": layout.map_text,
        "config": config,
        "policy_accuracy": float(accuracy.mean()),
        "policy_accuracy_min": float(accuracy.min()),
        "policy_accuracy_max": float(accuracy.max()),
        "training_steps": int(steps),
        "train_seconds": float(train_seconds),
        "wall_seconds": float(wall_seconds),
        "metrics": metrics,
        "ranking_tnr": sorted(metrics, key=lambda m: -(metrics[m]["tnr"] or 0.0)),
        "paper": PAPER,
    }
