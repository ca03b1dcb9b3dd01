"""One trained environment as a Policy: saved to / loaded from .npz, cached per layout and seed.

The app (demo and study) runs on a Policy: its greedy actions, the four
confidence maps, the ground-truth accuracy, and optimal actions for the
simulated supervisor.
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
from core.sim.budget import resolve_budget
from core.sim.oracle import evaluable_masks, rollout_accuracy, supervisor_actions
from core.sim.train import train_batch
from core.sim.trigger import unconfident_states
from core.sim.world import EnvSpec, World, env_for_seed  # env_for_seed: also importable from here

POLICY_SCHEMA = 1
_ARRAYS = ("q", "actions", "evaluable", "accurate", "optimal", "distance")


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
    settings, _ = resolve_budget(settings or Settings(), layout)
    env, rng = env_for_seed(layout, seed)
    train_rng, metric_rng = rng.spawn(2)
    world = World(layout)
    tables = train_batch(world, [env], settings, train_rng, progress=progress)
    scores = compute_scores(tables, settings, metric_rng)
    actions = greedy_actions(tables.q)
    evaluable = evaluable_masks(world, [env])
    slip = settings.world.slip
    accurate = rollout_accuracy(world, [env], actions, settings.evaluate.horizon, slip)
    distance, optimal = supervisor_actions(world, [env], settings.train.gamma, slip)
    arrays = {
        "q": tables.q[0], "actions": actions[0], "evaluable": evaluable[0], "accurate": accurate[0] & evaluable[0],
        "optimal": optimal[0], "distance": distance[0],
    }
    maps = {name: np.where(evaluable[0], sc[0], np.nan) for name, sc in scores.items()}
    digest = _digest(layout, env, {**arrays, **{f"score_{k}": v for k, v in maps.items()}})
    return Policy(layout=layout, env=env, scores=maps, settings=settings, seed=seed, sha256=digest,
                  _world=[world], **arrays)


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
    except InputError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"policy file is incomplete or damaged ({exc})") from None
    S = World(policy_layout).n_states
    if fields["q"].shape != (S, 3) or any(v.shape != (S,) for v in scores.values()):
        raise InputError(path, "policy arrays do not match the layout's size")
    if set(scores) != set(METRICS):
        raise InputError(path, f"policy file lacks confidence maps for {sorted(set(METRICS) - set(scores))}")
    return Policy(layout=layout or policy_layout, env=env, scores=scores, settings=settings,
                  seed=int(meta["seed"]), sha256=str(meta["sha256"]), **fields)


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
    settings, _ = resolve_budget(settings or Settings(), layout)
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
