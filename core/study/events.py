"""The events of a supervised round, declared once: every type the round engine and the card game log.

`core.study.round.RoundEngine` and `core.study.cards.CardGame` build each event with `event()`, so
its keys are the declared ones in the declared order; the session journal and record carry them
(`core.study.schema`), and a replay applies them (`core.study.replay`). The counters a round's
events add up to are declared here too (`COUNTS`). Adding a key to an event: one `Field` in its
type below, `optional=True` where logs written before it must stay readable (`core.study.schema`
says more).
"""

from __future__ import annotations

from typing import Any

from core.shapes import Bool, Field, Int, ListOf, Num, Obj, OneOf, Tagged, Text, ordered
from core.sim.world import ACTIONS

SECONDS = Num(lo=0, unit="seconds")
COUNT = Int(lo=0)
CONTROLLER = Obj((Field("name", Text(), "The controller's registered name (`robot`, `human`, ...)."),),
                 say="an object with a name", doc="The handover controller as its `describe()` gives it.")
COUNTS = (
    Field("targets_found", COUNT, "Balls reached (by the robot or the human)."),
    Field("traps", COUNT, "Times the robot ended in the trap."),
    Field("matches", COUNT, "Card pairs found."),
    Field("handovers", COUNT, "Times control passed from the robot to the human."),
    Field("alarms", COUNT, "Alarms the robot raised (reminder rings not counted)."),
    Field("robot_actions", COUNT, "Actions the robot took by itself."),
    Field("human_actions", COUNT, "Actions from the keyboard that moved the robot."),
)
"""The counters of a round, in the order a record writes them."""
COUNT_KEYS = tuple(f.name for f in COUNTS)
"""The counter names, in record order."""

MAX_EVENT_S = 7 * 24 * 3600.0
"""Latest time of an event in its round: a week, far beyond any round (at most 4 h) or an untimed practice."""
T = Field("t", Num(0, MAX_EVENT_S, unit="seconds"), "Seconds into the round: when it happened (a key: when its "
          "bytes were read; a scheduled event: when it was processed).")
T_DUE = Field("t_due", SECONDS, "A scheduled event (robot step, reminder, trap release, card turned back, round "
              "end): when it was due.", optional=True)
EVENT_TIMES = (
    Field("t_shown", SECONDS, "When the first frame drawn after the event went out to the terminal, stamped as "
          "the write that ends it began (robot events; absent headless and when nothing on screen changed).",
          optional=True),
    Field("t_bell", SECONDS, "alarm: when its first bell (BEL) went out to the terminal, stamped as the write "
          "carrying it began (absent headless and with no beeps).", optional=True),
)
"""The times a round learns only after the event: when the terminal got what showed it (added to the event
afterwards, from the journal's event_times lines)."""
CLOCK_ANCHOR = Obj((
    Field("monotonic_ns", Int(), "CLOCK_MONOTONIC at the round's t = 0, in nanoseconds."),
    Field("wall_ns", Int(), "The wall clock (UTC, nanoseconds since 1970) read together with it."),
), say="an object with integers monotonic_ns and wall_ns",
    doc="Both clocks at the round's t = 0: round time t happened at monotonic_ns + t x 1e9 (docs/timing.md).")
ANY_EVENT = Obj((T, Field("type", Text(), "What happened."), T_DUE, *EVENT_TIMES),
                say="an object with a number 't' and a string 'type'",
                doc="One event of the round engine or the card game (a type not listed here has these keys).")
STATE = Field("state", Int(), "The robot's state index.")
BY = Field("by", OneOf(("robot", "human")), "Whose action led there.")
CARD_PAIR = ListOf(Int(lo=0), length=2, say="two card indexes")


ANSWER = (
    Field("latency_s", SECONDS, "Seconds since the alarm this action answers (since its bell when latency_from "
          "is bell).", optional=True),
    Field("latency_from", OneOf(("bell", "alarm")), "Whether latency_s counts from the alarm's t_bell or (no bell "
          "written) from its t.", optional=True),
    Field("before_alarm", Bool(), "It answered the alarm but was stamped before the alarm's bell; no latency.",
          optional=True),
)
"""The keys of a human action that answers an alarm."""


def _event(name: str, doc: str, *fields: Field) -> tuple[str, Obj]:
    return name, Obj((T, Field("type", OneOf((name,)), "The event's type."), T_DUE, *fields, *EVENT_TIMES), doc=doc)


EVENT_TYPES = dict((
    _event("round_start", "The round begins.", Field("controller", CONTROLLER, "The controller."),
           Field("duration_s", SECONDS, "Planned length (0 = untimed)."),
           Field("action_rate_hz", Num(lo=0), "Robot actions per second."),
           Field("clock", CLOCK_ANCHOR, "The clock anchor of t = 0 (a live round).", optional=True)),
    _event("spawn", "The robot is placed: at the start, after a target or the trap, or by hand.", STATE,
           Field("pose", ListOf(Int(), length=3, say="[row, col, heading]"), "Where it stands, and its heading."),
           Field("reason", Text(), "Why: start, target, trap or placed (a reader takes others as placed).")),
    *(_event(kind, f"The {who} moved the robot.",
             Field("action", OneOf(ACTIONS), "The action (L, R, F)."),
             Field("state_from", Int(), "State before."), Field("state_to", Int(), "State after."),
             *(ANSWER if who == "human" else ()))
      for kind, who in (("robot_action", "robot"), ("human_action", "human"))),
    _event("take_control", "The human took control (Space).", STATE),
    _event("return_control", "The human gave control back (Space).", STATE),
    _event("alarm", "The robot asks for help (or reminds of an unanswered alarm).", STATE,
           Field("beeps", COUNT, "Bells rung."), Field("repeat", Bool(), "A reminder of the alarm before.")),
    _event("resume", "The robot goes on by itself after the re-check.", STATE),
    _event("target_found", "The ball was reached.", STATE, BY),
    _event("trap", "The robot fell into the trap.", STATE,
           Field("stuck_until", Num(), "Round time it is released."), BY),
    _event("round_end", "The round ended.", Field("reason", Text(), "time (its length ran out) or stopped."),
           *(f for f in COUNTS if f.name != "matches"),
           Field("alarm_pending", Bool(), "An alarm was still unanswered.")),
    _event("card_flip", "A card was turned face up.", Field("index", Int(lo=0), "The card."),
           Field("symbol", Text(), "Its face.")),
    _event("card_match", "Two cards matched.", Field("cards", CARD_PAIR, "The two cards."),
           Field("symbol", Text(), "Their face."), Field("matches", COUNT, "Pairs found so far.")),
    _event("board_cleared", "Every pair of the board is found.", Field("board", Int(lo=0), "The board.")),
    _event("card_mismatch", "Two cards did not match.", Field("cards", CARD_PAIR, "The two cards.")),
    _event("card_hide", "Unmatched cards turned back.", Field("cards", ListOf(Int(lo=0)), "The cards.")),
    _event("board_dealt", "A new board was dealt.", Field("board", Int(lo=0), "Its number.")),
))
"""Every event type the round engine and the card game log, with its keys in the order written."""
EVENT = Tagged(tag="type", shapes=tuple(EVENT_TYPES.items()), other=ANY_EVENT)


def event(kind: str, t: float, due: float | None = None, **values: Any) -> dict[str, Any]:
    """An event of `kind` at round time t (`due`: when it was scheduled, if it was), keys in the declared
    order; ValueError for an undeclared key."""
    return ordered(EVENT_TYPES[kind], {"t": t, "type": kind, **({} if due is None else {"t_due": due}), **values})

