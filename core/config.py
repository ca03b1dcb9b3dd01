"""Every setting of the simulation evaluation, as frozen dataclasses.

Settings come from defaults, then a YAML experiment file (``--config FILE``),
then ``--set section.key=value`` overrides; results record the full set
(``settings_to_dict``). Names follow SPEC section 9.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from .errors import InputError
from .files import read_text


@dataclass(frozen=True)
class TrainConfig:
    """Tabular Q-learning (SPEC 2)."""

    start: str = "random"
    """Where training episodes start: `random` (a random evaluable state) or `fixed` (the layout's start)."""
    alpha: float = 0.0085
    """Learning rate."""
    gamma: float = 0.95
    """Discount factor."""
    epsilon: float = 0.1
    """Exploration rate of the epsilon-greedy behaviour policy."""
    max_steps: int = 100
    """Cap on actions per training episode."""
    episodes: int = 9000
    """Training episodes per environment (paper: 9,000)."""


@dataclass(frozen=True)
class HucbConfig:
    """Historical upper confidence bound (SPEC 4.4, after White & White 2010)."""

    score: str = "signed"
    """`signed`: UCB - Q (default, reproduces the paper); `absolute`: |Q - UCB| (the paper's words). Smaller = more confident."""
    history: int = 20
    """N: recent Q(s, a) values kept per state-action pair."""
    group: int = 3
    """k: values averaged per bootstrap group."""
    samples: int = 0
    """B: bootstrap groups drawn; 0 means B = N."""
    percentile: float = 90.0
    """Percentile of the sorted group means taken as the upper bound."""


@dataclass(frozen=True)
class GaussianConfig:
    """Gaussian choice difficulty (SPEC 4.3)."""

    z: float = 1.2816
    """Standard-normal quantile of the upper value (1.2816 = 90th percentile)."""


@dataclass(frozen=True)
class HandoverConfig:
    """The handover trigger (SPEC 5)."""

    fraction: float = 0.15
    """Share of evaluable states, least confident first, that trigger a handover."""


@dataclass(frozen=True)
class EvaluateConfig:
    """The simulation protocol (paper Section III)."""

    envs: int = 200
    """Random environments (goal and trap draws)."""
    seed: int = 0
    """Seed of every random draw of the run."""
    horizon: int = 30
    """An action is accurate if the greedy rollout from it reaches the goal within this many actions."""
    autonomy_starts: int = 100
    """Supervised rollouts per environment for the autonomy fraction."""
    autonomy_max_steps: int = 100
    """Cap on actions per supervised rollout."""
    sweep: tuple[float, ...] = (0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.40, 0.50)
    """Flagged fractions of the threshold sweep (beyond the paper)."""
    chunk: int = 0
    """Environments whose tables are held in memory at once; 0 = as many as fit in 256 MiB."""


@dataclass(frozen=True)
class Settings:
    """All settings of one evaluation run."""

    train: TrainConfig = field(default_factory=TrainConfig)
    """Q-learning."""
    hucb: HucbConfig = field(default_factory=HucbConfig)
    """Historical upper confidence bound."""
    gaussian: GaussianConfig = field(default_factory=GaussianConfig)
    """Gaussian choice difficulty."""
    handover: HandoverConfig = field(default_factory=HandoverConfig)
    """Handover trigger."""
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    """Evaluation protocol."""

    def validate(self, source: str | Path | None = None) -> "Settings":
        """Raise InputError on values outside their domain; return self."""
        checks = [
            (self.train.start in ("random", "fixed"), "train.start must be 'random' or 'fixed'"),
            (0.0 < self.train.alpha <= 1.0, "train.alpha must be in (0, 1]"),
            (0.0 <= self.train.gamma <= 1.0, "train.gamma must be in [0, 1]"),
            (0.0 <= self.train.epsilon <= 1.0, "train.epsilon must be in [0, 1]"),
            (self.train.max_steps >= 1, "train.max_steps must be >= 1"),
            (self.train.episodes >= 1, "train.episodes must be >= 1"),
            (self.hucb.score in ("signed", "absolute"), "hucb.score must be 'signed' or 'absolute'"),
            (self.hucb.history >= 1, "hucb.history must be >= 1"),
            (1 <= self.hucb.group <= max(self.hucb.history, 1), "hucb.group must be in [1, hucb.history]"),
            (self.hucb.samples >= 0, "hucb.samples must be >= 0"),
            (0.0 <= self.hucb.percentile <= 100.0, "hucb.percentile must be in [0, 100]"),
            (0.0 < self.handover.fraction < 1.0, "handover.fraction must be in (0, 1)"),
            (self.evaluate.envs >= 1, "evaluate.envs must be >= 1"),
            (self.evaluate.horizon >= 1, "evaluate.horizon must be >= 1"),
            (self.evaluate.autonomy_starts >= 0, "evaluate.autonomy_starts must be >= 0"),
            (self.evaluate.autonomy_max_steps >= 1, "evaluate.autonomy_max_steps must be >= 1"),
            (all(0.0 < f < 1.0 for f in self.evaluate.sweep), "evaluate.sweep fractions must be in (0, 1)"),
            (self.evaluate.chunk >= 0, "evaluate.chunk must be >= 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(source, message)
        return self

    @property
    def hucb_samples(self) -> int:
        """B, with 0 resolved to N."""
        return self.hucb.samples or self.hucb.history


SECTIONS = {f.name: f.type for f in fields(Settings)}


def settings_to_dict(settings: Settings) -> dict[str, Any]:
    """Nested plain dict, JSON-ready (tuples become lists)."""
    out = dataclasses.asdict(settings)
    out["evaluate"]["sweep"] = list(settings.evaluate.sweep)
    return out


def _section_class(name: str):
    return {f.name: type(getattr(Settings(), f.name)) for f in fields(Settings)}[name]


def _coerce(source, key: str, value: Any, default: Any) -> Any:
    """Convert a YAML/CLI value to the type of the default, or raise InputError."""
    try:
        if isinstance(default, bool):
            if isinstance(value, bool):
                return value
            raise ValueError
        if isinstance(default, int):
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            return int(value)
        if isinstance(default, float):
            if isinstance(value, bool):
                raise ValueError
            return float(value)
        if isinstance(default, tuple):
            if not isinstance(value, (list, tuple)):
                raise ValueError
            return tuple(float(v) for v in value)
        if isinstance(default, str):
            if not isinstance(value, str):
                raise ValueError
            return value
    except (TypeError, ValueError):
        pass
    else:
        return value
    raise InputError(source, f"{key}: expected {type(default).__name__}, got {value!r}")


def apply_mapping(settings: Settings, data: Any, source: str | Path | None) -> Settings:
    """Apply a nested {section: {key: value}} mapping onto settings."""
    if data is None:
        return settings
    if not isinstance(data, dict):
        raise InputError(source, "an experiment config must be a mapping of sections")
    for section, values in data.items():
        if section not in SECTIONS:
            raise InputError(source, f"unknown section {section!r} (known: {', '.join(SECTIONS)})")
        if not isinstance(values, dict):
            raise InputError(source, f"section {section!r} must be a mapping")
        current = getattr(settings, section)
        known = {f.name for f in fields(current)}
        changes = {}
        for key, value in values.items():
            if key not in known:
                raise InputError(source, f"unknown setting {section}.{key} (known: {', '.join(sorted(known))})")
            changes[key] = _coerce(source, f"{section}.{key}", value, getattr(current, key))
        settings = replace(settings, **{section: replace(current, **changes)})
    return settings


def load_config(path: str | Path, settings: Settings | None = None) -> Settings:
    """Read a YAML experiment file onto settings (defaults if None)."""
    settings = settings or Settings()
    path = Path(path)
    text = read_text(path, "experiment config", 1 << 20)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        raise InputError(path, "not valid YAML", None if line is None else line + 1) from None
    return apply_mapping(settings, data, path).validate(path)


def apply_overrides(settings: Settings, overrides: list[str] | None) -> Settings:
    """Apply `section.key=value` strings (values parsed as YAML scalars)."""
    for item in overrides or []:
        key, sep, raw = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot or not name:
            raise InputError("--set", f"expected section.key=value, got {item!r}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        settings = apply_mapping(settings, {section: {name: value}}, "--set")
    return settings.validate("--set")
