"""One trained environment as a Policy: saved to / loaded from .npz, cached per layout and seed.

The app (demo and study) runs on a Policy: its greedy actions, the four
confidence maps, the ground-truth accuracy, and optimal actions for the
simulated supervisor.

File schema 2 adds optional members, so that a policy can go on learning
(`core.sim.learn`): the training tables behind the confidence maps (visit
counts, Welford mean/M2, the HUCB ring buffer; Q is the `q` array), the
counts of the human labels learned from so far, and the learning history.
Schema-1 files still load; without tables, a policy that was never updated
gets them back by re-running its training, which is deterministic in its
seed and settings (`policy_tables`). The hash covers the same arrays as in
schema 1, so a policy trained today has the hash it had before.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from core import __version__
from core.sim.config import Settings, apply_mapping, settings_to_dict
from core.errors import InputError
from core.files import write_output
from core.sim.layout import HEADINGS, Layout, layout_from_dict
from core.sim.metrics import METRICS, compute_scores, greedy_actions
from core.sim.oracle import evaluable_masks, rollout_accuracy, shortest_paths
from core.sim.train import TrainedTables, train_batch
from core.sim.trigger import unconfident_states
from core.sim.world import EnvSpec, World, env_for_seed  # env_for_seed: also importable from here

POLICY_SCHEMA = 2
_ARRAYS = ("q", "actions", "evaluable", "accurate", "optimal", "distance")
_TABLES = ("visits", "w_n", "w_mean", "w_m2", "hist", "hist_n")
"""Training tables saved as `tables_<name>` (schema 2, optional); Q is the policy's `q`."""


@dataclass(frozen=True)
class Policy:
    """A trained policy for one environment, with its confidence maps."""

    layout: Layout
    """The layout it was trained on."""
    env: EnvSpec
    """Goal and trap of this environment."""
    q: np.ndarray
    """(S, 3) Q-table."""
    actions: np.ndarray
    """(S,) greedy action, 0=L 1=R 2=F."""
    scores: dict[str, np.ndarray]
    """Metric name -> (S,) oriented confidence (higher = more confident; NaN off the evaluable states)."""
    evaluable: np.ndarray
    """(S,) free cell, neither goal nor trap."""
    accurate: np.ndarray
    """(S,) greedy rollout reaches the goal within the horizon."""
    optimal: np.ndarray
    """(S,) an optimal action on the true dynamics."""
    distance: np.ndarray
    """(S,) actions to the goal under optimal play (-1 unreachable)."""
    settings: Settings
    """Settings it was trained with."""
    seed: int
    """Seed of the training run."""
    sha256: str = ""
    """Hash of the arrays and the layout (identifies the policy in session logs)."""
    tables: TrainedTables | None = field(default=None, repr=False, compare=False)
    """The training tables (a batch of one) the confidence maps come from; None if the file had none."""
    label_counts: np.ndarray | None = field(default=None, repr=False, compare=False)
    """(S, 3) human labels learned from so far, per state and action (None: never updated)."""
    learning: dict | None = field(default=None, compare=False)
    """History of the updates from handovers (method, labels, parent hash, seed, settings), or None."""
    _world: list = field(default_factory=list, repr=False, compare=False)

    def world(self) -> World:
        """The layout's transition tables (built once)."""
        if not self._world:
            self._world.append(World(self.layout))
        return self._world[0]

    def unconfident(self, metric: str, fraction: float | None = None, threshold: float | None = None) -> np.ndarray:
        """(S,) states that trigger a handover under `metric` (`core.sim.trigger.unconfident_states`)."""
        return unconfident_states(self.scores, self.evaluable, metric, fraction, threshold)

    @property
    def accuracy(self) -> float:
        """Share of evaluable states whose greedy action is accurate."""
        return float(self.accurate[self.evaluable].mean())

    @property
    def episodes(self) -> int:
        return self.settings.train.episodes

    def info(self) -> dict:
        """The policy block of a session log."""
        return {"sha256": self.sha256, "seed": self.seed, "episodes": self.episodes}


def _digest(layout: Layout, env: EnvSpec, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"layout": layout.to_dict(), "goal": env.goal, "trap": env.trap}, sort_keys=True).encode())
    for name in sorted(arrays):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


def train_policy(layout: Layout, seed: int, settings: Settings | None = None,
                 progress: Callable[[int, int], None] | None = None) -> Policy:
    """Train one environment of the layout and compute its confidence maps."""
    settings = settings or Settings()
    env, rng = env_for_seed(layout, seed)
    train_rng, metric_rng = rng.spawn(2)
    world = World(layout)
    tables = train_batch(world, [env], settings, train_rng, progress=progress)
    return policy_from_tables(layout, env, tables, settings, seed, metric_rng, world)


def policy_from_tables(layout: Layout, env: EnvSpec, tables: TrainedTables, settings: Settings, seed: int,
                       metric_rng: np.random.Generator, world: World | None = None,
                       label_counts: np.ndarray | None = None, learning: dict | None = None) -> Policy:
    """The Policy of one environment's tables: greedy actions, the four maps (recomputed), accuracy, optimal play."""
    world = world or World(layout)
    scores = compute_scores(tables, settings, metric_rng)
    actions = greedy_actions(tables.q)
    evaluable = evaluable_masks(world, [env])
    accurate = rollout_accuracy(world, [env], actions, settings.evaluate.horizon)
    distance, optimal = shortest_paths(world, [env])
    arrays = {
        "q": tables.q[0], "actions": actions[0], "evaluable": evaluable[0], "accurate": accurate[0] & evaluable[0],
        "optimal": optimal[0], "distance": distance[0],
    }
    maps = {name: np.where(evaluable[0], sc[0], np.nan) for name, sc in scores.items()}
    digest = _digest(layout, env, {**arrays, **{f"score_{k}": v for k, v in maps.items()}})
    return Policy(layout=layout, env=env, scores=maps, settings=settings, seed=seed, sha256=digest,
                  tables=tables, label_counts=label_counts, learning=learning, _world=[world], **arrays)


def policy_tables(policy: Policy, progress: Callable[[int, int], None] | None = None) -> TrainedTables:
    """The policy's training tables: from its file, else by re-running its (deterministic) training.

    A re-run must give the policy's own hash; an updated policy without its
    tables cannot be rebuilt and is refused.
    """
    if policy.tables is not None:
        return policy.tables
    if policy.learning:
        raise InputError("policy", "this updated policy carries no training tables and cannot be rebuilt from its seed")
    again = train_policy(policy.layout, policy.seed, policy.settings, progress)
    if again.sha256 != policy.sha256:
        raise InputError("policy", f"re-running its training (seed {policy.seed}, {policy.episodes} episodes) gives "
                         f"policy {again.sha256[:12]}, not {policy.sha256[:12]}: another version trained it")
    return again.tables


def save_policy(policy: Policy, path: str | Path) -> Path:
    """Write the policy as .npz (arrays + a JSON header), atomically."""
    path = Path(path)
    meta = {
        "schema": POLICY_SCHEMA,
        "app_version": __version__,
        "layout": policy.layout.to_dict(),
        "goal": list(policy.env.goal),
        "trap": list(policy.env.trap) if policy.env.trap is not None else None,
        "settings": settings_to_dict(policy.settings),
        "seed": policy.seed,
        "sha256": policy.sha256,
        "metrics": list(policy.scores),
    }
    arrays = {name: getattr(policy, name) for name in _ARRAYS}
    arrays.update({f"score_{k}": v for k, v in policy.scores.items()})
    if policy.tables is not None:
        arrays.update({f"tables_{k}": getattr(policy.tables, k)[0] for k in _TABLES})
        meta["training_steps"] = int(policy.tables.steps)
    if policy.label_counts is not None:
        arrays["label_counts"] = np.asarray(policy.label_counts, dtype=np.int64)
    if policy.learning:
        meta["learning"] = policy.learning
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return write_output(path, buf.getvalue(), "policy file")


def load_policy(path: str | Path, layout: Layout | None = None) -> Policy:
    """Read a policy file; refuse one from another layout or a newer schema."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a directory, not a policy file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except PermissionError:
        raise InputError(path, "permission denied") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise InputError(path, f"not a policy file ({type(exc).__name__})") from None
    try:
        meta = json.loads(bytes(arrays.pop("meta")).decode())
    except (KeyError, ValueError, UnicodeDecodeError):
        raise InputError(path, "not a policy file (no header)") from None
    schema = meta.get("schema")
    if not isinstance(schema, int) or schema > POLICY_SCHEMA:
        raise InputError(path, f"policy schema {schema!r} is newer than this version of handover reads ({POLICY_SCHEMA})")
    try:
        saved = meta["layout"]
        # The saved mapping itself, not YAML text rebuilt from it: a name
        # such as "#1" or "yes" would not survive a round trip through YAML.
        policy_layout = layout_from_dict(
            {k: saved[k] for k in ("name", "start_heading", "map", "description") if k in saved},
            f"{path} (embedded layout)")
        if layout is not None and (layout.grid != policy_layout.grid or layout.start_heading != policy_layout.start_heading):
            raise InputError(path, f"trained on layout {saved['name']!r}, which differs from {layout.name!r} ({layout.source})")
        settings = apply_mapping(Settings(), meta["settings"], path)
        env = EnvSpec(goal=tuple(meta["goal"]), trap=tuple(meta["trap"]) if meta["trap"] is not None else None)
        fields = {name: arrays[name] for name in _ARRAYS}
        scores = {k[len("score_"):]: v for k, v in arrays.items() if k.startswith("score_")}
        learning = meta.get("learning")
        if learning is not None and not isinstance(learning, dict):
            raise ValueError("learning must be an object")
    except InputError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"policy file is incomplete or damaged ({exc})") from None
    S = World(policy_layout).n_states
    if fields["q"].shape != (S, 3) or any(v.shape != (S,) for v in scores.values()):
        raise InputError(path, "policy arrays do not match the layout's size")
    if set(scores) != set(METRICS):
        raise InputError(path, f"policy file lacks confidence maps for {sorted(set(METRICS) - set(scores))}")
    tables = _tables_of(arrays, fields["q"], settings, meta, path)
    counts = arrays.get("label_counts")
    if counts is not None and (counts.shape != (S, 3) or counts.dtype.kind not in "iu" or (counts < 0).any()):
        raise InputError(path, "policy file's label counts are damaged")
    return Policy(layout=layout or policy_layout, env=env, scores=scores, settings=settings,
                  seed=int(meta["seed"]), sha256=str(meta["sha256"]), tables=tables,
                  label_counts=None if counts is None else counts.astype(np.int64), learning=learning or None,
                  **fields)


def _tables_of(arrays: dict, q: np.ndarray, settings: Settings, meta: dict, path: Path) -> TrainedTables | None:
    """The optional training tables of a schema-2 file (None when absent), checked against Q's shape."""
    present = [k for k in _TABLES if f"tables_{k}" in arrays]
    if not present:
        return None
    if len(present) != len(_TABLES):
        raise InputError(path, f"policy file's training tables are incomplete (missing "
                         f"{', '.join(k for k in _TABLES if k not in present)})")
    t = {k: arrays[f"tables_{k}"] for k in _TABLES}
    S = q.shape[0]
    shapes = {"visits": (S,), "w_n": (S, 3), "w_mean": (S, 3), "w_m2": (S, 3), "hist_n": (S, 3)}
    if any(t[k].shape != shape for k, shape in shapes.items()) or t["hist"].shape[:2] != (S, 3) \
            or t["hist"].ndim != 3 or t["hist"].shape[2] != settings.hucb.history:
        raise InputError(path, "policy file's training tables do not match its Q-table and hucb.history")
    ints = ("visits", "w_n", "hist_n")
    if any(t[k].dtype.kind not in "iu" for k in ints) or any(t[k].dtype.kind != "f" for k in t if k not in ints):
        raise InputError(path, "policy file's training tables have the wrong number types")
    return TrainedTables(q=q[None].astype(np.float64), steps=int(meta.get("training_steps", 0)),
                         **{k: v[None].astype(np.int64 if k in ints else np.float64) for k, v in t.items()})


def cache_dir() -> Path:
    """$HANDOVER_CACHE, else $XDG_CACHE_HOME/confidence-handover, else ~/.cache/confidence-handover."""
    if os.environ.get("HANDOVER_CACHE"):
        return Path(os.environ["HANDOVER_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache")
    return Path(base) / "confidence-handover"


def cache_key(layout: Layout, seed: int, settings: Settings) -> str:
    blob = json.dumps({"layout": layout.to_dict(), "heading": HEADINGS[layout.start_heading], "seed": seed,
                       "settings": settings_to_dict(settings), "schema": POLICY_SCHEMA, "v": __version__},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def cached_policy(layout: Layout, seed: int, settings: Settings | None = None,
                  progress: Callable[[int, int], None] | None = None, cache: Path | None = None) -> Policy:
    """Train once per (layout, seed, settings), then load from the cache."""
    settings = settings or Settings()
    folder = Path(cache) if cache is not None else cache_dir()
    # The name is only a readable prefix (the key is the hash): keep it to
    # safe characters, so a name like "a/b" or "../x" stays inside the folder.
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", layout.name).lstrip(".")[:40] or "layout"
    path = folder / f"{safe}-{seed}-{cache_key(layout, seed, settings)}.npz"
    if path.exists():
        try:
            return load_policy(path, layout)
        except InputError:
            pass  # a damaged cache entry is retrained, not fatal
    policy = train_policy(layout, seed, settings, progress)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        save_policy(policy, path)
    except (OSError, InputError):
        pass  # a read-only cache only costs the next start its training time
    return policy
