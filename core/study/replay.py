"""A session played back from its events: the state of a round at any moment, headless.

A round's log is the list of events the round engine and the card game
emitted (`core.study.round`, `core.study.cards`). Applying them in order
rebuilds everything the participant saw: where the robot stood, who was in
control, whether an alarm waited or the robot sat in the trap, which cards
lay face up or cleared, and the counters (targets, traps, matches,
handovers, alarms, robot and human actions, response latencies). At the end
of a round these counters equal the round's record (the tests check it on
simulated and on keyboard-typed sessions).

Order and time. Robot events and card events are two streams; each is in
time order as logged, but a card that turns back after its delay is logged
when the clock next moves, so it can follow a robot event of a later time.
Each stream keeps its own order, and the two are merged by time
(`order_events`). The state at time t is every event up to t applied;
`seek` rebuilds from the nearest checkpoint (every `CHECKPOINT_EVERY`
events), so seeking back and forth gives exactly the state of playing
from the start.

`RoundReplay` exposes the surface `tui.widgets.supervision.SupervisionView`
draws from (the engine's `state`, `pose`, `in_control`, ..., and a card game
in `cards`), so the supervision view shows a replay as it showed the round.
`load_replay` reads a record (``P07.json``, complete or not: the rounds that
ended) or a journal alone (``P07.jsonl``: every attempt at a round, a round
cut short replayed up to its last event).
"""

from __future__ import annotations

import bisect
import json
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from core.errors import InputError, excerpt
from core.sim.layout import Layout, layout_from_dict, load_named_layout
from core.sim.world import EnvSpec, env_for_seed, pose_of
from core.study.cards import grid_shape
from core.study.controllers.base import HUMAN, ROBOT

CHECKPOINT_EVERY = 64
"""Events between two stored states: a seek applies at most this many events."""
CARD_EVENTS = frozenset({"card_flip", "card_match", "card_mismatch", "card_hide", "board_cleared", "board_dealt"})
"""Event types of the card game (the other stream is the robot's)."""
INITIAL_CONTROL = {"teleop": HUMAN}
"""Who drives at the start of a round, by controller name (the robot, unless named here)."""
COUNT_KEYS = ("targets_found", "traps", "matches", "handovers", "alarms", "robot_actions", "human_actions")
"""The counters of a round record (`core.study.session.ROUND_COUNT_KEYS`)."""
UNKNOWN_FACE = "?"
"""A card's face before the log has shown it (only face-down cards: a shown face is always logged)."""
DEFAULT_CARD_PAIRS = 8
MAX_EVENTS = 1_000_000
"""Events of one round a replay takes (a 2-minute round logs a few hundred)."""


# ---- one round's events -----------------------------------------------------

def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def stream_of(event: dict) -> str:
    """`cards` or `robot`: which part of the round logged the event."""
    return "cards" if event.get("type") in CARD_EVENTS else "robot"


def order_events(events: Iterable[dict]) -> tuple[list[dict], list[float]]:
    """(events, times) in replay order: each stream in its logged order, the two merged by time.

    An event's time is its `t`, or the latest time logged before it in its
    stream if that is later (a stream never runs backwards). Events without
    a numeric `t` and a string `type` are left out.
    """
    latest = {"robot": 0.0, "cards": 0.0}
    keyed = []
    for i, e in enumerate(events):
        if not isinstance(e, dict) or not _is_num(e.get("t")) or not isinstance(e.get("type"), str):
            continue
        s = stream_of(e)
        latest[s] = max(latest[s], float(e["t"]))
        keyed.append((latest[s], i, e))
    keyed.sort(key=lambda k: (k[0], k[1]))
    return [e for _, _, e in keyed], [t for t, _, _ in keyed]


@dataclass(frozen=True)
class RoundTimeline:
    """One attempt at a round, as logged."""

    index: int
    """Round index (0 = the first round)."""
    condition: str
    """`robot` or `human` (or another controller's name)."""
    controller: dict
    """The controller as logged (`describe()`)."""
    duration_s: float
    """Planned length of the round; 0 = untimed."""
    events: tuple[dict, ...]
    """The round's events as logged (journal or record order)."""
    status: str
    """`ended` (it has its round_end), `cut short` (the log stops inside it), `aborted` (stopped, replayed
    on resume) or `in progress` (a journal followed live)."""
    record: dict | None = None
    """The round's counters as the log recorded them at its end (None unless ended)."""
    attempt: int = 1
    """1 for the first attempt at this round index, 2 after a resume replayed it, ..."""
    note: str = ""
    """Why an aborted round stopped, as logged."""

    @property
    def ended(self) -> bool:
        return self.status == "ended"

    @property
    def label(self) -> str:
        """"round 1 (robot)", "round 2 (human), attempt 1, aborted"."""
        out = f"round {self.index + 1} ({excerpt(self.condition, 20)})"
        if self.attempt > 1 or self.status == "aborted":
            out += f", attempt {self.attempt}"
        if self.status != "ended":
            out += f", {self.status}"
        return out


# ---- the state of a round -----------------------------------------------------

@dataclass
class ReplayState:
    """Everything shown of a round at one moment (the result of applying its first events)."""

    n_cards: int
    """Cards on the board."""
    t: float = 0.0
    """Round clock, seconds."""
    state: int = -1
    """The robot's state index (-1 before its first spawn)."""
    control: str = ROBOT
    """Who drives: `robot` or `human`."""
    alarm: bool = False
    """A robot-initiated alarm waits for the human's action."""
    stuck_until: float | None = None
    """Round time the trap penalty ends, or None when not in the trap."""
    started: bool = False
    """The round_start event was applied."""
    finished: bool = False
    """The round_end event was applied."""
    end_reason: str | None = None
    """Why the round ended (`time`, `stopped`), from its round_end."""
    targets_found: int = 0
    """Balls reached."""
    traps: int = 0
    """Times the robot ended in the trap."""
    handovers: int = 0
    """Times control passed from the robot to the human."""
    alarms: int = 0
    """Alarms raised (reminder rings not counted)."""
    alarm_repeats: int = 0
    """Reminder rings of an unanswered alarm."""
    robot_actions: int = 0
    """Actions the robot took by itself."""
    human_actions: int = 0
    """Actions from the keyboard that moved the robot."""
    response_latency_s: list[float] = field(default_factory=list)
    """Seconds from each alarm to the action answering it."""
    matches: int = 0
    """Card pairs found."""
    flips: int = 0
    """Cards turned face up."""
    boards: int = 1
    """Boards dealt so far (the first one before the round)."""
    faces: list[str | None] = field(default_factory=list)
    """Face of each card as far as the log has shown it on this board (None: not shown yet)."""
    face_up: list[bool] = field(default_factory=list)
    """Turned up in the current try."""
    cleared: list[bool] = field(default_factory=list)
    """Matched on this board."""
    last: dict | None = None
    """The last event applied."""

    def __post_init__(self) -> None:
        if not self.faces:
            self._new_board()

    def _new_board(self) -> None:
        self.faces = [None] * self.n_cards
        self.face_up = [False] * self.n_cards
        self.cleared = [False] * self.n_cards

    def copy(self) -> "ReplayState":
        out = ReplayState(**{f.name: getattr(self, f.name) for f in fields(self)})
        out.response_latency_s = list(self.response_latency_s)
        out.faces, out.face_up, out.cleared = list(self.faces), list(self.face_up), list(self.cleared)
        return out

    @property
    def stuck(self) -> bool:
        return self.stuck_until is not None

    def counts(self) -> dict[str, Any]:
        """The counters under the names of a round record (plus `response_latency_s`)."""
        out = {key: getattr(self, key) for key in COUNT_KEYS}
        out["response_latency_s"] = list(self.response_latency_s)
        return out

    # ---- one event --------------------------------------------------------

    def apply(self, e: dict, controller: str = ROBOT) -> None:
        """Apply one event (unknown types only become `last`)."""
        kind = e.get("type")
        self.t = max(self.t, float(e.get("t", self.t)))
        self.last = e
        handler = _APPLY.get(kind)
        if handler is not None:
            handler(self, e, controller)

    def _round_start(self, e: dict, controller: str) -> None:
        self.started = True
        self.control = INITIAL_CONTROL.get(controller, ROBOT)

    def _spawn(self, e: dict, controller: str) -> None:
        self.state = _int(e.get("state"), self.state)
        self.stuck_until = None  # a respawn after the trap ends the penalty

    def _move(self, e: dict, controller: str) -> None:
        self.state = _int(e.get("state_to"), self.state)
        if e["type"] == "robot_action":
            self.robot_actions += 1
            return
        self.human_actions += 1
        if _is_num(e.get("latency_s")):
            self.response_latency_s.append(float(e["latency_s"]))
        # One action answers the alarm; an alarm at once after it is a new one, a resume hands back.
        self.alarm = False

    def _alarm(self, e: dict, controller: str) -> None:
        if e.get("repeat"):
            self.alarm_repeats += 1
            return
        self.alarms += 1
        self.alarm = True
        self._to(HUMAN)

    def _take(self, e: dict, controller: str) -> None:
        self._to(HUMAN)

    def _back(self, e: dict, controller: str) -> None:
        self._to(ROBOT)

    def _to(self, who: str) -> None:
        if who == HUMAN and self.control != HUMAN:
            self.handovers += 1
        self.control = who

    def _target(self, e: dict, controller: str) -> None:
        self.targets_found += 1

    def _trap(self, e: dict, controller: str) -> None:
        self.traps += 1
        self.stuck_until = float(e["stuck_until"]) if _is_num(e.get("stuck_until")) else self.t

    def _end(self, e: dict, controller: str) -> None:
        self.finished = True
        self.end_reason = e.get("reason") if isinstance(e.get("reason"), str) else None

    def _card(self, i: Any) -> int | None:
        i = _int(i, -1)
        return i if 0 <= i < self.n_cards else None

    def _flip(self, e: dict, controller: str) -> None:
        i = self._card(e.get("index"))
        self.flips += 1
        if i is not None:
            self.face_up[i] = True
            if isinstance(e.get("symbol"), str):
                self.faces[i] = e["symbol"]

    def _match(self, e: dict, controller: str) -> None:
        self.matches += 1
        for i in map(self._card, _list(e.get("cards"))):
            if i is not None:
                self.cleared[i], self.face_up[i] = True, False

    def _hide(self, e: dict, controller: str) -> None:
        for i in map(self._card, _list(e.get("cards"))):
            if i is not None:
                self.face_up[i] = False

    def _dealt(self, e: dict, controller: str) -> None:
        self._new_board()
        self.boards = _int(e.get("board"), self.boards + 1)


_APPLY: dict[str, Callable[[ReplayState, dict, str], None]] = {
    "round_start": ReplayState._round_start,
    "spawn": ReplayState._spawn,
    "robot_action": ReplayState._move,
    "human_action": ReplayState._move,
    "alarm": ReplayState._alarm,
    "take_control": ReplayState._take,
    "return_control": ReplayState._back,
    "resume": ReplayState._back,
    "target_found": ReplayState._target,
    "trap": ReplayState._trap,
    "round_end": ReplayState._end,
    "card_flip": ReplayState._flip,
    "card_match": ReplayState._match,
    "card_hide": ReplayState._hide,
    "board_dealt": ReplayState._dealt,
}


def _int(v: Any, default: int) -> int:
    return int(v) if isinstance(v, int) and not isinstance(v, bool) else default


def _list(v: Any) -> list:
    return v if isinstance(v, list) else []


# ---- playing a round --------------------------------------------------------------

class _Stats:
    """The counters as the supervision view reads them (`engine.stats`)."""

    def __init__(self, replay: "RoundReplay"):
        self._replay = replay

    def __getattr__(self, name: str) -> Any:
        return getattr(self._replay.snapshot, name)


class _NoController:
    """A replay hands nothing to a controller: no Space, no retuning."""

    uses_toggle = False


class ReplayCards:
    """The card board of a replay, as `tui.widgets.cards.CardBoard` reads a `CardGame`.

    Nothing is played on it: `flip` and the cursor do nothing. `advance`
    returns a marker list when the board changed since the last call (the
    board redraws only then).
    """

    def __init__(self, replay: "RoundReplay"):
        self._replay = replay
        self.rows, self.cols = grid_shape(replay.n_cards)
        self.cursor = (-1, -1)
        self._seen = -1

    @property
    def shape(self) -> tuple[int, int]:
        return self.rows, self.cols

    @property
    def cards(self) -> list[str]:
        return [f if f is not None else UNKNOWN_FACE for f in self._replay.snapshot.faces]

    @property
    def face_up(self) -> list[bool]:
        return self._replay.snapshot.face_up

    @property
    def cleared(self) -> list[bool]:
        return self._replay.snapshot.cleared

    @property
    def matches(self) -> int:
        return self._replay.snapshot.matches

    @property
    def cursor_index(self) -> int:
        return -1  # no cursor: nobody plays

    def visible(self, index: int) -> bool:
        return self.face_up[index] or self.cleared[index]

    def advance(self, t: float) -> list[dict]:
        version = self._replay.card_version
        if version == self._seen:
            return []
        self._seen = version
        return [{"type": "cards_changed", "version": version}]

    def flip(self, index: int, t: float) -> list[dict]:
        return []

    def flip_cursor(self, t: float = 0.0) -> list[dict]:
        return []

    def move_cursor(self, drow: int, dcol: int) -> tuple[int, int]:
        return self.cursor


class RoundReplay:
    """A round played back: move its clock (`seek`, `advance`, `step`), read its state.

    The attributes the supervision view draws from are those of
    `core.study.round.RoundEngine`; `cards` is the matching card game.
    `live=True` follows a round still being played (`extend` adds events as
    they arrive; the clock may run past the last event up to the round's
    length).
    """

    def __init__(self, timeline: RoundTimeline, env: EnvSpec, cols: int, n_cards: int, live: bool = False):
        self.env = env
        """Goal and trap (drawn on the maze)."""
        self.cols = int(cols)
        self.n_cards = int(n_cards)
        self.live = live
        self.controller = _NoController()
        self.on_alarm: Callable[[int], None] | None = None
        """Unused: a replay rings no bell (the view sets it)."""
        self.stats = _Stats(self)
        self.cards = ReplayCards(self)
        self.card_version = 0
        """Changes whenever the card board may look different."""
        self.load(timeline)

    # ---- the round ---------------------------------------------------------

    def load(self, timeline: RoundTimeline, live: bool | None = None) -> None:
        """Play another round (or attempt) from its start."""
        if live is not None:
            self.live = live
        self.timeline = timeline
        self._controller_name = str((timeline.controller or {}).get("name", timeline.condition))
        events = list(timeline.events)
        if len(events) > MAX_EVENTS:
            raise InputError(None, f"{timeline.label}: {len(events):,} events, more than a replay takes "
                                   f"({MAX_EVENTS:,})")
        self._raw: list[dict] = events
        self.events, self.times = order_events(events)
        self._checkpoints: list[ReplayState] = [self._fresh()]
        self.snapshot = self._fresh()
        self.position = 0
        """Events applied so far."""
        self.card_version += 1

    def _fresh(self) -> ReplayState:
        return ReplayState(n_cards=self.n_cards)

    def extend(self, new_events: Sequence[dict]) -> None:
        """More events of a live round; the state stays at its time (call `seek` to move on)."""
        if not new_events:
            return
        t = self.snapshot.t
        self._raw.extend(new_events)
        events, times = order_events(self._raw)
        # Where the order changed (a late card event slots in before a robot one), stored states are stale.
        same = 0
        for a, b in zip(self.events, events):
            if a is not b:
                break
            same += 1
        self.events, self.times = events, times
        del self._checkpoints[same // CHECKPOINT_EVERY + 1:]
        if self.position > same:
            self._rebuild(min(self.position, len(events)))
        self.snapshot.t = t

    @property
    def count(self) -> int:
        """Events in the round."""
        return len(self.events)

    @property
    def end_t(self) -> float:
        """The last moment of the replay: the round's end; for a round cut short, its last event."""
        last = self.times[-1] if self.times else 0.0
        if self.live and not self.ended:
            return max(last, self.timeline.duration_s) if self.timeline.duration_s > 0 else math.inf
        return last

    @property
    def ended(self) -> bool:
        """The round's end is in the log (applied or not)."""
        return bool(self.events) and self.events[-1].get("type") == "round_end" or self.timeline.ended

    @property
    def at_end(self) -> bool:
        """Every event applied and the clock at the end."""
        return self.position >= self.count and self.snapshot.t >= self.end_t - 1e-9

    # ---- moving the clock ------------------------------------------------------

    def goto(self, n: int) -> list[dict]:
        """Exactly the first n events applied (clock at the n-th event's time); the events applied forward."""
        n = max(0, min(int(n), self.count))
        if n >= self.position:
            out = self._apply_until(n)
        else:
            self._rebuild(n)
            out = []
        self.snapshot.t = self.times[n - 1] if n else 0.0
        return out

    def seek(self, t: float) -> list[dict]:
        """The state at round time t (clamped to the replay's span); the events applied forward."""
        t = min(max(0.0, float(t)), self.end_t)
        n = bisect.bisect_right(self.times, t + 1e-9)
        if n >= self.position:
            out = self._apply_until(n)
        else:
            self._rebuild(n)
            out = []
        self.snapshot.t = max(t, self.times[n - 1] if n else 0.0)
        return out

    def advance(self, t: float) -> list[dict]:
        """Engine surface: move the clock to t (back or forward)."""
        return self.seek(t)

    def step(self) -> list[dict]:
        """Apply the next event (the clock goes to its time)."""
        if self.position >= self.count:
            self.snapshot.t = self.end_t if math.isfinite(self.end_t) else self.snapshot.t
            return []
        return self.goto(self.position + 1)

    def _apply_until(self, n: int) -> list[dict]:
        out = self.events[self.position:n]
        for i in range(self.position, n):
            self._apply(i)
        return out

    def _apply(self, i: int) -> None:
        e = self.events[i]
        self.snapshot.apply(e, self._controller_name)
        if e["type"] in CARD_EVENTS:
            self.card_version += 1
        self.position = i + 1
        if self.position % CHECKPOINT_EVERY == 0 and len(self._checkpoints) == self.position // CHECKPOINT_EVERY:
            self._checkpoints.append(self.snapshot.copy())

    def _rebuild(self, n: int) -> None:
        k = min(n // CHECKPOINT_EVERY, len(self._checkpoints) - 1)
        self.snapshot = self._checkpoints[k].copy()
        self.position = k * CHECKPOINT_EVERY
        self.card_version += 1
        self._apply_until(n)

    # ---- what the view draws ------------------------------------------------------

    @property
    def t(self) -> float:
        return self.snapshot.t

    @property
    def state(self) -> int:
        return self.snapshot.state

    @property
    def pose(self) -> tuple[int, int, int]:
        return pose_of(self.snapshot.state, self.cols)

    @property
    def in_control(self) -> str:
        return self.snapshot.control

    @property
    def alarm_active(self) -> bool:
        return self.snapshot.alarm

    @property
    def stuck(self) -> bool:
        return self.snapshot.stuck

    @property
    def finished(self) -> bool:
        return self.snapshot.finished

    @property
    def remaining_s(self) -> float | None:
        d = self.timeline.duration_s
        return None if d <= 0 else max(0.0, d - self.snapshot.t)

    def human_toggle(self, t: float) -> list[dict]:
        return []

    def human_action(self, index: int, t: float) -> list[dict]:
        return []


# ---- reading a session --------------------------------------------------------------

@dataclass(frozen=True)
class SessionReplay:
    """A session's rounds, ready to play back."""

    source: str
    """The file read."""
    participant: str
    """Participant id."""
    pilot: bool
    """A pilot (e.g. simulated) session."""
    complete: bool
    """The session reached its end."""
    config: dict
    """The study config as logged."""
    layout: Layout
    """The maze."""
    env: EnvSpec
    """Goal and trap."""
    env_source: str
    """Where goal and trap came from ("the layout and seed 0", "the round events")."""
    policy_info: dict
    """The log's policy block (sha256, seed, episodes)."""
    condition_order: tuple[str, ...]
    """The two conditions in playing order."""
    rounds: tuple[RoundTimeline, ...]
    """Every round (attempt) to replay, in playing order."""
    from_journal: bool
    """Read from the journal (else from the record)."""
    notes: tuple[str, ...] = ()
    """What the reader noticed (a torn last line, rounds that cannot be shown)."""

    @property
    def n_cards(self) -> int:
        """Cards on a board: twice the config's pairs (more if an event names a higher card)."""
        pairs = self.config.get("card_pairs") if isinstance(self.config, dict) else None
        n = 2 * (int(pairs) if isinstance(pairs, int) and not isinstance(pairs, bool) and pairs > 0
                 else DEFAULT_CARD_PAIRS)
        for r in self.rounds:
            for e in r.events:
                i = e.get("index") if e.get("type") == "card_flip" else None
                if isinstance(i, int) and not isinstance(i, bool) and 0 <= i < 4096:
                    n = max(n, i + 1)
        return n + n % 2

    def round_for(self, number: int | None) -> int:
        """Position in `rounds` of round `number` (1-based; its last attempt that ended, else its last);
        None = the first."""
        if number is None:
            return 0
        picks = [i for i, r in enumerate(self.rounds) if r.index == number - 1]
        if not picks:
            have = sorted({r.index + 1 for r in self.rounds})
            raise InputError("--round", f"{self.source} has no round {number} to replay "
                                        f"(rounds there: {', '.join(map(str, have)) or 'none'})")
        ended = [i for i in picks if self.rounds[i].ended]
        return (ended or picks)[-1]

    def replay(self, position: int = 0, live: bool = False) -> RoundReplay:
        """A RoundReplay of rounds[position], at its start."""
        return RoundReplay(self.rounds[position], self.env, self.layout.cols, self.n_cards, live=live)


def load_replay(path: str | Path) -> SessionReplay:
    """Read a record or a journal for replay; InputError (one line) if it cannot be replayed."""
    from core.study.session import load_session, read_journal

    path = Path(path)
    notes: list[str] = []
    if path.suffix == ".jsonl":
        lines, torn = read_journal(path)
        head, rounds = journal_rounds(lines, path)
        if torn:
            notes.append(f"the journal's last line was cut short ({torn} bytes) and is left out")
        meta, from_journal = head, True
    else:
        if path.is_dir():
            raise InputError(path, "is a folder; give a session's record (P07.json) or journal (P07.jsonl)")
        data = load_session(path)
        rounds = record_rounds(data)
        meta, from_journal = data, False
    if not rounds:
        raise InputError(path, "no round was played in this session: nothing to replay")
    config = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    layout = log_layout(meta, path)
    policy_info = meta.get("policy") if isinstance(meta.get("policy"), dict) else {}
    env, env_source = log_env(layout, config, policy_info, rounds)
    order = meta.get("condition_order")
    return SessionReplay(
        source=str(path),
        participant=str(meta.get("participant") or path.stem),
        pilot=bool(meta.get("pilot")),
        complete=bool(meta.get("complete")),
        config=config,
        layout=layout,
        env=env,
        env_source=env_source,
        policy_info=policy_info,
        condition_order=tuple(map(str, order)) if isinstance(order, list) else (),
        rounds=tuple(rounds),
        from_journal=from_journal,
        notes=tuple(notes),
    )


def _duration(events: Sequence[dict], fallback: Any) -> float:
    for e in events[:4]:
        if isinstance(e, dict) and e.get("type") == "round_start" and _is_num(e.get("duration_s")):
            return float(e["duration_s"])
    return float(fallback) if _is_num(fallback) and fallback >= 0 else 0.0


def record_rounds(data: dict) -> list[RoundTimeline]:
    """The rounds of a (validated) session record: every one of them ended."""
    out = []
    for r in data["rounds"]:
        events = r["events"]
        counts = {k: r[k] for k in (*COUNT_KEYS, "response_latency_s")}
        out.append(RoundTimeline(index=int(r["index"]), condition=str(r["condition"]), controller=r["controller"],
                                 duration_s=_duration(events, r.get("duration_s")), events=tuple(events),
                                 status="ended", record=counts))
    return out


def make_timeline(current: dict, status: str, record: dict | None = None, note: str = "",
                  round_s: Any = None) -> RoundTimeline:
    """A timeline from a round read off a journal: `current` has index, condition, controller, events and
    attempt; `record` is its round_end's counters; `round_s` the config's length (if no event says)."""
    events = current["events"]
    duration = record.get("duration_s") if record and _is_num(record.get("duration_s")) else round_s
    counts = None if record is None else {k: record.get(k) for k in (*COUNT_KEYS, "response_latency_s")}
    return RoundTimeline(index=current["index"], condition=current["condition"], controller=current["controller"],
                         duration_s=_duration(events, duration), events=tuple(events), status=status, record=counts,
                         attempt=current.get("attempt", 1), note=note)


def journal_rounds(lines: Sequence[dict], source: str | Path) -> tuple[dict, list[RoundTimeline]]:
    """(header, every attempt at a round in journal order): ended, aborted, or cut short at the end."""
    from core.study.follow import LiveJournal

    if not lines or lines[0].get("kind") != "header":
        raise InputError(source, "journal does not start with a session header", 1)
    journal = LiveJournal()
    journal.feed(lines)
    current = journal.current_timeline()
    if current is not None:  # a file read once: what was in progress when it was written stopped there
        current = replace(current, status="cut short")
    return dict(lines[0]), journal.attempts + ([current] if current is not None else [])


def log_layout(meta: dict, source: str | Path) -> Layout:
    """The maze of a log: the shipped layout its config names when it is the same maze (so its policy
    hash matches), else the maze as logged."""
    lay = meta.get("layout")
    if not isinstance(lay, dict):
        raise InputError(source, "layout: missing")
    config = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    name = config.get("layout")
    if isinstance(name, str) and name.strip():
        try:
            named = load_named_layout(name)
        except (InputError, OSError):
            named = None
        if named is not None and named.map_text == lay.get("map") and \
                named.to_dict()["start_heading"] == lay.get("start_heading"):
            return named
    return layout_from_dict({k: lay[k] for k in ("name", "map", "start_heading") if k in lay}, source)


def log_env(layout: Layout, config: dict, policy_info: dict, rounds: Sequence[RoundTimeline]) -> tuple[EnvSpec, str]:
    """Goal and trap of a log without its policy: the environment of the layout and seed, checked against
    where the events found the ball and the trap (those win if they disagree)."""
    seed = policy_info.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool):
        seed = config.get("seed")
    env, source = None, ""
    if isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0:
        try:
            env, _ = env_for_seed(layout, seed)
            source = f"the layout and seed {seed}"
        except (InputError, RuntimeError):
            env = None
    goals, traps = set(), set()
    for r in rounds:
        for e in r.events:
            if e.get("type") in ("target_found", "trap") and isinstance(e.get("state"), int):
                row, col, _ = pose_of(e["state"], layout.cols)
                (goals if e["type"] == "target_found" else traps).add((row, col))
    if env is not None and goals <= {env.goal} and traps <= {env.trap}:
        return env, source
    goal = next(iter(goals)) if len(goals) == 1 else (env.goal if env else layout.goal or layout.start)
    trap = next(iter(traps)) if len(traps) == 1 else (env.trap if env else layout.trap)
    return EnvSpec(goal=tuple(goal), trap=None if trap is None else tuple(trap)), "the round events"


# ---- the policy, for the confidence maps -------------------------------------------------

def replay_policy(session: SessionReplay, progress: Callable[[int, int], None] | None = None,
                  cache: Path | None = None) -> tuple[Any, str]:
    """(the study's policy rebuilt from the log's config, "") or (None, why not).

    The policy counts only if its hash is the one the log names: then the
    maps shown are the ones the participant saw.
    """
    from core.study.config import study_config_from_dict
    from core.study.policy import study_policy

    logged = session.policy_info.get("sha256")
    try:
        cfg = study_config_from_dict(session.config, session.source)
        policy = study_policy(cfg, progress=progress, cache=cache, source=session.source, layout=session.layout)
    except InputError as exc:
        return None, f"the policy cannot be rebuilt ({exc.message})"
    if not logged:
        return None, "the log names no policy hash"
    if policy.sha256 != logged:
        return None, (f"the policy rebuilt from the log's config differs from the one the session ran "
                      f"({policy.sha256[:12]} vs {str(logged)[:12]})")
    return policy, ""


def compare_counts(replayed: dict, recorded: dict | None) -> list[str]:
    """Counters where a replay's end differs from the record (empty: they agree)."""
    if recorded is None:
        return []
    out = []
    for key in (*COUNT_KEYS, "response_latency_s"):
        if key not in recorded:
            continue
        a, b = replayed.get(key), recorded.get(key)
        if key == "response_latency_s":
            same = isinstance(b, list) and len(a) == len(b) and all(abs(x - y) < 1e-6 for x, y in zip(a, b))
        else:
            same = a == b
        if not same:
            out.append(f"{key}: replayed {json.dumps(a)}, recorded {json.dumps(b)}")
    return out


def describe_event(e: dict | None) -> str:
    """One event in a few words, for the line under a replay ("human F, answering the alarm after 1.25 s")."""
    if not e:
        return "before the first event"
    kind = e.get("type")
    text = _DESCRIBE.get(kind)
    if text is None:
        return excerpt(str(kind), 40)
    try:
        return text(e)
    except (KeyError, TypeError, ValueError):
        return excerpt(str(kind), 40)


def _answered(e: dict) -> str:
    return f", answering the alarm after {e['latency_s']:.2f} s" if _is_num(e.get("latency_s")) else ""


def _cards(e: dict) -> str:
    return " and ".join(str(i + 1) for i in _list(e.get("cards")) if isinstance(i, int))


_DESCRIBE: dict[str, Callable[[dict], str]] = {
    "round_start": lambda e: "the round starts",
    "spawn": lambda e: {"start": "the robot is placed", "target": "the robot starts again after the target",
                        "trap": "the robot starts again after the trap"}.get(e.get("reason"), "the robot is placed"),
    "robot_action": lambda e: f"robot {excerpt(e.get('action'), 3)}",
    "human_action": lambda e: f"human {excerpt(e.get('action'), 3)}{_answered(e)}",
    "alarm": lambda e: "the alarm rings again" if e.get("repeat") else "ALARM: the robot asks for help",
    "take_control": lambda e: "the human takes control",
    "return_control": lambda e: "the human hands control back",
    "resume": lambda e: "the robot goes on by itself",
    "target_found": lambda e: f"target found by the {excerpt(e.get('by', 'robot'), 10)}",
    "trap": lambda e: f"into the trap, stuck until {float(e['stuck_until']):.1f} s" if _is_num(e.get("stuck_until"))
    else "into the trap",
    "round_end": lambda e: {"time": "time is up"}.get(e.get("reason"), "the round is stopped"),
    "card_flip": lambda e: f"card {int(e['index']) + 1} turned: {excerpt(e.get('symbol'), 3)}",
    "card_match": lambda e: f"cards {_cards(e)} match ({excerpt(e.get('symbol'), 3)})",
    "card_mismatch": lambda e: f"cards {_cards(e)} do not match",
    "card_hide": lambda e: f"cards {_cards(e)} turned back",
    "board_cleared": lambda e: "board cleared",
    "board_dealt": lambda e: "a new board is dealt",
}
