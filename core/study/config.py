"""The study config (SPEC 6): one YAML file holds every setting of a session.

Loaded and validated like layouts: unknown keys and wrong types are an
InputError naming the file and the line. `studies/paper.yaml` holds the
paper's settings.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import yaml

from core.errors import InputError
from core.files import read_text
from core.study.round import RoundConfig

METRICS = ("count", "choice_difficulty", "gaussian_choice_difficulty", "hucb")
CONDITIONS = ("robot", "human")
"""`robot` = robot-initiated handover, `human` = human-initiated."""
ORDERS = ("counterbalanced", "robot-first", "human-first")
PARTICIPANT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,31}$")
MAX_FILE_BYTES = 1 << 20


@dataclass(frozen=True)
class StudyConfig:
    """Every setting of a study session."""

    round_s: float = 120.0
    """Length of each timed round in seconds (paper: 2 minutes)."""
    practice_s: float = 0.0
    """Length of the practice round in seconds; 0 = untimed (the participant ends it)."""
    practice_controller: str = "human"
    """Handover controller of the practice round (any registered name)."""
    action_rate_hz: float = 2.0
    """Robot actions per second."""
    trap_penalty_s: float = 3.0
    """Seconds the robot is stuck in the trap before it respawns."""
    alarm_beeps: int = 3
    """Terminal bells per alarm (a visible alert is always shown as well)."""
    alarm_interval_s: float = 4.0
    """Ring an unanswered alarm again this often; 0 = ring once."""
    metric: str = "hucb"
    """Confidence metric of the robot-initiated condition."""
    handover_fraction: float = 0.15
    """Share of evaluable states, least confident first, where the robot asks for help."""
    handover_threshold: float | None = None
    """Explicit oriented-score threshold instead of the fraction (null = use the fraction)."""
    card_pairs: int = 8
    """Pairs on the memory board (8 = a 4 x 4 board)."""
    card_flip_back_s: float = 1.0
    """Seconds a mismatched pair (and a cleared board) stays visible."""
    layout: str = "default"
    """Maze: a shipped layout name or a path to a layout YAML (relative to the config file)."""
    seed: int = 0
    """Seed of training, of the environment (goal and trap) and of every round's draws."""
    episodes: int = 9000
    """Q-learning episodes of the policy (paper: 9,000)."""
    order: str = "counterbalanced"
    """Condition order: `counterbalanced` (from the participant number), `robot-first` or `human-first`."""

    def validate(self, source: str | Path | None = None, lines: dict[str, int] | None = None) -> "StudyConfig":
        """Raise InputError on a value outside its domain; return self."""
        lines = lines or {}

        def fail(key: str, message: str) -> None:
            raise InputError(source or "study config", f"{key}: {message}", lines.get(key))

        for key in ("round_s", "practice_s", "trap_penalty_s", "alarm_interval_s", "card_flip_back_s"):
            v = getattr(self, key)
            if not math.isfinite(v) or v < 0:
                fail(key, f"must be a number >= 0, got {v!r}")
        if self.round_s <= 0:
            fail("round_s", "must be > 0")
        if not (math.isfinite(self.action_rate_hz) and 0 < self.action_rate_hz <= 50):
            fail("action_rate_hz", f"must be in (0, 50], got {self.action_rate_hz!r}")
        if not 0 <= self.alarm_beeps <= 10:
            fail("alarm_beeps", f"must be 0..10, got {self.alarm_beeps!r}")
        if self.metric not in METRICS:
            fail("metric", f"unknown metric {self.metric!r} (known: {', '.join(METRICS)})")
        if not 0.0 < self.handover_fraction < 1.0:
            fail("handover_fraction", f"must be in (0, 1), got {self.handover_fraction!r}")
        if self.handover_threshold is not None and not math.isfinite(self.handover_threshold):
            fail("handover_threshold", "must be a finite number or null")
        from core.study.cards import MAX_PAIRS

        if not 2 <= self.card_pairs <= MAX_PAIRS:
            fail("card_pairs", f"must be 2..{MAX_PAIRS}, got {self.card_pairs!r}")
        if not self.layout.strip():
            fail("layout", "must name a layout")
        if self.seed < 0:
            fail("seed", f"must be >= 0, got {self.seed!r}")
        if self.episodes < 1:
            fail("episodes", f"must be >= 1, got {self.episodes!r}")
        if self.order not in ORDERS:
            fail("order", f"must be one of {', '.join(ORDERS)}, got {self.order!r}")
        from core.study.controllers import CONTROLLERS

        if self.practice_controller not in CONTROLLERS:
            fail("practice_controller", f"unknown controller {self.practice_controller!r} (known: {', '.join(sorted(CONTROLLERS))})")
        return self

    def round_config(self, practice: bool = False) -> RoundConfig:
        """Timing of a round (or of the practice) for the round engine."""
        return RoundConfig(
            duration_s=self.practice_s if practice else self.round_s,
            action_rate_hz=self.action_rate_hz,
            trap_penalty_s=self.trap_penalty_s,
            alarm_beeps=self.alarm_beeps,
            alarm_interval_s=self.alarm_interval_s,
        )

    def controller_params(self, condition: str) -> dict[str, Any]:
        """Parameters for `make_controller(condition, policy=..., **params)`."""
        if condition == "robot":
            if self.handover_threshold is not None:
                return {"metric": self.metric, "threshold": self.handover_threshold}
            return {"metric": self.metric, "fraction": self.handover_fraction}
        return {}

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (the session log's `config`)."""
        return dataclasses.asdict(self)


FIELDS = {f.name: f for f in fields(StudyConfig)}
_DEFAULTS = StudyConfig()


def _coerce(key: str, value: Any) -> Any:
    """Value converted to the field's type; ValueError with the expectation."""
    default = getattr(_DEFAULTS, key)
    if key == "handover_threshold":
        if value is None:
            return None
        default = 0.0
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise ValueError("expected true or false")
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            isinstance(value, float) and not value.is_integer()
        ):
            raise ValueError("expected a whole number")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError("expected a number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError("expected text")
        return value
    raise ValueError("unsupported setting")  # pragma: no cover


def study_config_from_dict(data: Any, source: str | Path | None = None, lines: dict[str, int] | None = None,
                           base: StudyConfig | None = None) -> StudyConfig:
    """Validate a mapping of settings onto `base` (defaults if None)."""
    lines = lines or {}
    src = source or "study config"
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(src, f"a study config must be a YAML mapping of settings, got {type(data).__name__}")
    changes = {}
    for key, value in data.items():
        if key not in FIELDS:
            raise InputError(src, f"unknown setting {key!r} (known: {', '.join(FIELDS)})", lines.get(str(key)))
        try:
            changes[key] = _coerce(key, value)
        except ValueError as exc:
            raise InputError(src, f"{key}: {exc}, got {value!r}", lines.get(key)) from None
    return replace(base or StudyConfig(), **changes).validate(src, lines)


def _key_lines(root, source: str | Path) -> dict[str, int]:
    """File line of each top-level setting; a setting given twice is an error
    (YAML would silently keep the last one)."""
    from core.sim.layout import _key_nodes

    nodes = _key_nodes(root, str(source), duplicate="setting {key!r} given twice (first on line {first})")
    return {k: line for k, (line, _) in nodes.items()}


def parse_study_config(text: str, source: str | Path = "<memory>") -> StudyConfig:
    """Validate study-config YAML text, or raise InputError."""
    from core.sim.layout import _load_yaml  # one YAML reader, one set of messages

    if "\x00" in text:
        raise InputError(source, "not a text file (binary data)")
    root, data = _load_yaml(text, str(source))
    return study_config_from_dict(data, source, _key_lines(root, source))


def load_study_config(path: str | Path) -> StudyConfig:
    """Read and validate a study config file.

    A relative `layout:` path is resolved against the config file's folder.
    """
    path = Path(path)
    text = read_text(path, "study config", MAX_FILE_BYTES)
    cfg = parse_study_config(text, path)
    lay = Path(cfg.layout)
    if (lay.suffix in (".yaml", ".yml") or len(lay.parts) > 1) and not lay.is_absolute():
        cfg = replace(cfg, layout=str(path.parent / lay))
    return cfg


def apply_study_overrides(cfg: StudyConfig, overrides: list[str] | None) -> StudyConfig:
    """Apply `key=value` strings (values parsed as YAML scalars), e.g. `round_s=10`."""
    for item in overrides or []:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise InputError("--set", f"expected key=value, got {item!r}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        cfg = study_config_from_dict({key.strip(): value}, "--set", base=cfg)
    return cfg


def check_participant(participant: str, flag: str = "--participant") -> str:
    """A participant id safe as a file name (letters, digits, _ and -, at most 32); `flag` names it in errors."""
    if not isinstance(participant, str) or not PARTICIPANT_RE.match(participant):
        raise InputError(
            flag,
            f"participant id must be 1-32 letters, digits, '_' or '-' starting with a letter or digit, got {participant!r}",
        )
    return participant


def condition_order(participant_id: str, order: str = "counterbalanced") -> list[str]:
    """The two conditions in the order this participant plays them.

    Counterbalanced by the number in the id: odd (P01, P03, ...) plays
    robot-initiated first, even (P02, P04, ...) human-initiated first.
    """
    check_participant(participant_id)
    if order == "robot-first":
        return ["robot", "human"]
    if order == "human-first":
        return ["human", "robot"]
    if order != "counterbalanced":
        raise InputError("order", f"must be one of {', '.join(ORDERS)}, got {order!r}")
    digits = "".join(ch for ch in participant_id if ch.isdigit())
    if not digits:
        raise InputError(
            "--participant", f"participant id {participant_id!r} has no number to counterbalance by; give the order explicitly"
        )
    return ["robot", "human"] if int(digits) % 2 == 1 else ["human", "robot"]
