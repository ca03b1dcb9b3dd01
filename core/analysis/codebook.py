"""The codebook of the tidy export: every column of every table, in one place.

`core.analysis.export` writes exactly these columns in this order, and
`codebook.md` / `codebook.json` are generated from the same definitions,
so the data and its documentation cannot drift apart. Types:

* ``integer``, ``number``, ``boolean`` (``TRUE`` / ``FALSE`` in CSV: base R,
  readr and pandas all read these as booleans),
* ``string`` (free text), ``category`` (one of ``allowed``; logs written by
  other tools may hold other text there, it is exported as it is),
* ``datetime`` (ISO-8601 in UTC, to the second),
* ``json`` (a JSON value as text, for the few nested event fields).

A missing value is an empty cell (CSV) or null (Parquet). In CSV, a text
cell that begins with a character a spreadsheet takes for the start of a
formula (``=``, ``+``, ``-``, ``@``, tab, carriage return) is written with a
``'`` before it, so opening the file runs nothing; Parquet keeps the text as
it is.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from core.analysis.logs import LATENCY_ORIGINS
from core.files import FORMULA_START
from core.sim.layout import HEADINGS
from core.sim.world import ACTIONS
from core.study.config import CONDITIONS
from core.study.surveys import AGE_RANGES, GAMING, SUS_ITEMS, TLX_QUESTIONS, TLX_SCALES

CODEBOOK_SCHEMA = 1
"""Version of codebook.json (and of the export's layout)."""
TYPES = ("string", "category", "integer", "number", "boolean", "datetime", "json")
ORDER_VALUES = ("robot-first", "human-first")
"""The two condition orders, as the export names them."""


@dataclass(frozen=True)
class Column:
    """One column of an exported table."""

    name: str
    """Column name (a valid identifier in R and pandas)."""
    type: str
    """One of TYPES."""
    meaning: str
    """What the value is, in a sentence."""
    unit: str | None = None
    """Unit of a number ("s", "count", "0-100 points"), None when it has none."""
    allowed: tuple | None = None
    """The values a category (or a bounded integer) takes; None when open."""
    nullable: bool = False
    """The cell may be empty."""
    source: str | None = None
    """Where in the session record the value comes from."""

    def pandas_dtype(self) -> str | None:
        """The dtype for `pandas.read_csv` (None for datetimes: pass them in `parse_dates`)."""
        if self.type == "integer":
            return "Int64" if self.nullable else "int64"
        if self.type == "boolean":
            return "boolean" if self.nullable else "bool"
        return {"number": "float64", "category": "category", "string": "string", "json": "string"}.get(self.type)

    def r_type(self) -> str:
        """The readr column type (`col_types` letter): i, d, l, c, f or T."""
        return {"integer": "i", "number": "d", "boolean": "l", "category": "f", "datetime": "T"}.get(self.type, "c")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "type": self.type,
            "meaning": self.meaning,
            "unit": self.unit,
            "allowed": list(self.allowed) if self.allowed is not None else None,
            "nullable": self.nullable,
            "source": self.source,
            "pandas_dtype": self.pandas_dtype(),
            "r_type": self.r_type(),
        }


@dataclass(frozen=True)
class Table:
    """One exported table (a CSV or Parquet file)."""

    name: str
    """File stem: participants, rounds, events."""
    rows: str
    """What one row is."""
    columns: tuple[Column, ...]
    """The columns, in file order."""

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.columns]

    def pandas_options(self) -> dict[str, Any]:
        """Keyword arguments for `pandas.read_csv` that give every column its type."""
        dtype = {c.name: c.pandas_dtype() for c in self.columns if c.pandas_dtype() is not None}
        dates = [c.name for c in self.columns if c.type == "datetime"]
        return {"dtype": dtype, "parse_dates": dates}

    def r_col_types(self) -> str:
        """The readr compact `col_types` string, one letter per column."""
        return "".join(c.r_type() for c in self.columns)


def _c(name, type_, meaning, unit=None, allowed=None, nullable=False, source=None) -> Column:
    assert type_ in TYPES, type_
    return Column(name, type_, meaning, unit, tuple(allowed) if allowed is not None else None, nullable, source)


PARTICIPANT = _c("participant", "string", "Participant id (the session's file name).", source="participant")
PILOT = _c("pilot", "boolean", "A pilot session (e.g. a simulated participant of `handover pilot`), not study data.",
           source="pilot")
CONDITION = _c("condition", "category", "Handover condition of the round: robot = robot-initiated, human = "
               "human-initiated.", allowed=CONDITIONS, source="rounds[].condition")
ROUND = _c("round", "integer", "Round number in playing order (1 = first round; the log's index + 1).",
           allowed=(1, 2), source="rounds[].index")

PARTICIPANTS = Table("participants", "one row per participant (session record)", (
    PARTICIPANT,
    PILOT,
    _c("complete", "boolean", "The session reached its end: both rounds, their surveys and the final survey.",
       source="complete"),
    _c("order", "category", "Condition order the participant played.", allowed=ORDER_VALUES,
       source="condition_order"),
    _c("started_at", "datetime", "When the session started (UTC). Pilot sessions are dated from 2000-01-01.",
       source="started_at"),
    _c("finished_at", "datetime", "When the session ended (UTC); empty while it is not complete.", nullable=True,
       source="finished_at"),
    _c("rounds_finished", "integer", "Rounds played to their end (with or without their surveys).", "count",
       allowed=(0, 1, 2), source="len(rounds)"),
    _c("rounds_in_analysis", "integer", "Rounds `handover analyze` uses (ended, both surveys answered).", "count",
       allowed=(0, 1, 2)),
    _c("more_effort", "category", "Final survey: In which round did you need more mental effort? "
       "(stored as the condition of that round)", allowed=CONDITIONS, nullable=True,
       source="final_survey.more_effort"),
    _c("more_intelligent", "category", "Final survey: In which round did the robot seem more intelligent? "
       "(stored as the condition of that round)", allowed=CONDITIONS, nullable=True,
       source="final_survey.more_intelligent"),
    _c("age_range", "category", "Final survey: age range in years.", allowed=AGE_RANGES, nullable=True,
       source="final_survey.age_range"),
    _c("gaming", "category", "Final survey: How often do you play video games?", allowed=GAMING, nullable=True,
       source="final_survey.gaming"),
    _c("free_text", "string", "Final survey: Anything else you would like to tell us? (empty when not answered)",
       nullable=True, source="final_survey.free_text"),
    _c("round_s", "number", "Configured length of each round.", "s", nullable=True, source="config.round_s"),
    _c("action_rate_hz", "number", "Configured robot actions per second.", "1/s", nullable=True,
       source="config.action_rate_hz"),
    _c("metric", "string", "Confidence metric of the robot-initiated condition.", nullable=True,
       source="config.metric"),
    _c("handover_fraction", "number", "Share of evaluable states, least confident first, where the robot asks "
       "for help.", "fraction 0-1", nullable=True, source="config.handover_fraction"),
    _c("handover_threshold", "number", "Explicit score threshold used instead of the fraction (empty: the "
       "fraction was used).", "score", nullable=True, source="config.handover_threshold"),
    _c("study_seed", "integer", "Seed of the policy's training, the environment and the rounds' draws.",
       nullable=True, source="config.seed"),
    _c("layout", "string", "Name of the maze.", source="layout.name"),
    _c("policy_sha256", "string", "SHA-256 of the trained policy the robot followed.", nullable=True,
       source="policy.sha256"),
    _c("policy_episodes", "integer", "Q-learning episodes of the policy.", "count", nullable=True,
       source="policy.episodes"),
    _c("learn_between_rounds", "string", "Learning method with which the robot learned from each round's human "
       "actions before the next round (empty: it did not; every round ran `policy_sha256`).", nullable=True,
       source="config.learn_between_rounds"),
    _c("app_version", "string", "Version of the program that wrote the session.", source="app_version"),
    _c("file", "string", "The session record the row comes from.", source="(file path)"),
))


def _tlx_columns() -> list[Column]:
    out = []
    for scale in TLX_SCALES:
        q = TLX_QUESTIONS[scale]
        out.append(_c(f"tlx_{scale}", "number", f"NASA-TLX {q['title']}: {q['question']} "
                      f"(0 = {q['low']}, 100 = {q['high']}).", "0-100 points", nullable=True,
                      source=f"rounds[].tlx.{scale}"))
    out.append(_c("tlx_score", "number", "Raw NASA-TLX: the mean of the six scales (higher = more workload).",
                  "0-100 points", nullable=True, source="rounds[].tlx.score"))
    return out


def _sus_columns() -> list[Column]:
    out = [_c(f"sus_{i}", "integer", f"SUS item {i}: {text} (1 = strongly disagree, 5 = strongly agree).",
              "1-5", allowed=(1, 2, 3, 4, 5), nullable=True, source=f"rounds[].sus.items[{i - 1}]")
           for i, text in enumerate(SUS_ITEMS, 1)]
    out.append(_c("sus_score", "number", "SUS score: 2.5 x (sum of (odd item - 1) + sum of (5 - even item)).",
                  "0-100 points", nullable=True, source="rounds[].sus.score"))
    return out


def _count(name: str, meaning: str) -> Column:
    return _c(name, "integer", meaning, "count", source=f"rounds[].{name}")


ROUNDS = Table("rounds", "one row per participant x finished round", (
    PARTICIPANT,
    PILOT,
    ROUND,
    CONDITION,
    _c("controller", "string", "Handover controller that ran the round (robot, human, or a baseline).",
       source="rounds[].controller.name"),
    _c("policy_sha256", "string", "SHA-256 of the policy the robot followed in this round: the round's own when "
       "the study learned between rounds, else the session's.", nullable=True,
       source="rounds[].policy_sha256, else policy.sha256"),
    _c("labels_learned", "integer", "Human actions the round's policy was updated from before the round (those "
       "of the previous round; empty when the study did not learn between rounds, and for its first round).",
       "count", nullable=True, source="rounds[].learned.labels"),
    _c("duration_s", "number", "Length of the round.", "s", source="rounds[].duration_s"),
    _count("targets_found", "Balls the robot reached (H1)."),
    _count("traps", "Times the robot entered the trap."),
    _count("matches", "Card pairs the participant matched (H2)."),
    _count("handovers", "Times control passed to the participant."),
    _count("alarms", "Alarms raised by the robot (a reminder of an unanswered alarm is not counted)."),
    _count("robot_actions", "Actions the robot took by itself."),
    _count("human_actions", "Actions the participant took."),
    _c("responses", "integer", "Alarms answered with a response latency.", "count",
       source="len(rounds[].response_latency_s)"),
    _c("response_latency_mean_s", "number", "Mean time from an alarm to the participant's answer (empty "
       "without answered alarms).", "s", nullable=True, source="mean(rounds[].response_latency_s)"),
    _c("response_latency_median_s", "number", "Median time from an alarm to the participant's answer (empty "
       "without answered alarms).", "s", nullable=True, source="median(rounds[].response_latency_s)"),
    _c("latency_from", "category", "What the round's response latencies count from: bell (each from its alarm's "
       "first bell written to the terminal, `t_bell`), alarm (from the alarm's own time: no bell was written, as "
       "in headless and simulated rounds), mixed (some of each), scheduled (a log from before bells were "
       "stamped: from the alarm's scheduled time). Empty without answered alarms.", allowed=LATENCY_ORIGINS,
       nullable=True, source="rounds[].events[].latency_from of the answers"),
    *_tlx_columns(),
    *_sus_columns(),
    _c("in_analysis", "boolean", "`handover analyze` uses this round (it ended and both surveys were answered)."),
))

EVENT_TYPES = ("round_start", "spawn", "robot_action", "human_action", "take_control", "return_control", "alarm",
               "resume", "target_found", "trap", "round_end", "card_flip", "card_match", "card_mismatch",
               "card_hide", "board_cleared", "board_dealt")
"""Event types the round engine and the card game write."""


def _field(name, type_, meaning, unit=None, allowed=None) -> Column:
    return _c(name, type_, meaning, unit, allowed, nullable=True, source=f"events[].{name}")


EVENT_FIELDS: tuple[Column, ...] = (
    _field("action", "category", "robot_action, human_action: the action taken (L = turn left 45 degrees, "
           "R = turn right 45 degrees, F = forward one cell).", allowed=ACTIONS),
    _field("state", "integer", "spawn, take_control, return_control, alarm, resume, target_found, trap: the "
           "robot's state ((row x columns + column) x 8 + heading)."),
    _field("state_from", "integer", "robot_action, human_action: state before the action."),
    _field("state_to", "integer", "robot_action, human_action: state after the action."),
    _field("t_due", "number", "Events the round's schedule caused (robot steps and what they lead to, alarm "
           "reminders, trap releases, the round end): when they were due; `t` is when the app processed them. "
           "Empty for events a key caused and in logs written before this field existed.", "s"),
    _field("t_shown", "number", "robot_action, alarm and the events of a robot step: when the first frame "
           "drawn after the event was written to the terminal (empty headless, when the step changed nothing "
           "on screen, and in older logs).", "s"),
    _field("t_bell", "number", "alarm: when its first terminal bell (BEL) went out to the terminal, stamped "
           "as the write carrying it began (empty headless, with 0 beeps, and in older logs).", "s"),
    _field("latency_s", "number", "human_action: seconds from the alarm it answered to the key's stamp (only "
           "on an answer), counted from the alarm's first bell when `latency_from` is bell.", "s"),
    _field("latency_from", "category", "human_action: what `latency_s` counts from: bell (the alarm's `t_bell`) "
           "or alarm (the alarm's `t`, when no bell was written: headless, 0 beeps, or the key came before "
           "the bell's write was reported). Empty in older logs, whose latency counts from the alarm's "
           "scheduled time.", allowed=("bell", "alarm")),
    _field("before_alarm", "boolean", "human_action: the key that answered the alarm was stamped before the "
           "alarm's bell (or the alarm itself): it acted, but gives no latency."),
    _c("pose_row", "integer", "spawn: row of the robot's cell (0 = top).", nullable=True, source="events[].pose[0]"),
    _c("pose_col", "integer", "spawn: column of the robot's cell (0 = left).", nullable=True,
       source="events[].pose[1]"),
    _c("pose_heading", "integer", "spawn: heading, 0-7 = " + ", ".join(HEADINGS) + " (45 degrees apart).",
       allowed=tuple(range(len(HEADINGS))), nullable=True, source="events[].pose[2]"),
    _field("reason", "string", "spawn: start, target, trap or placed; round_end: time (the clock ran out) or "
           "stopped."),
    _field("by", "category", "target_found, trap: who was in control.", allowed=CONDITIONS),
    _field("stuck_until", "number", "trap: round time at which the robot respawns.", "s"),
    _field("beeps", "integer", "alarm: terminal bells rung.", "count"),
    _field("repeat", "boolean", "alarm: a reminder of an alarm still unanswered."),
    _field("controller", "json", "round_start: the controller's description (name and settings)."),
    _field("duration_s", "number", "round_start: configured length of the round.", "s"),
    _field("action_rate_hz", "number", "round_start: robot actions per second.", "1/s"),
    _field("clock", "json", "round_start: the round's clock anchor {\"monotonic_ns\", \"wall_ns\"}, "
           "CLOCK_MONOTONIC and the wall clock (ns since 1970, UTC) read together at the round's t = 0: round "
           "time t happened at monotonic_ns + t x 1e9 (wall: wall_ns + t x 1e9). A round paused while the "
           "terminal was too small is anchored anew by the `clock` of its round_hold_end journal entry."),
    _field("index", "integer", "card_flip: card position on the board, row-major from 0."),
    _field("symbol", "string", "card_flip, card_match: the card's face."),
    _field("cards", "json", "card_match, card_mismatch, card_hide: the card positions (a JSON list)."),
    _field("matches", "integer", "card_match: pairs matched so far in the round.", "count"),
    _field("board", "integer", "board_cleared, board_dealt: boards dealt so far in the round.", "count"),
    _field("targets_found", "integer", "round_end: balls reached in the round.", "count"),
    _field("traps", "integer", "round_end: trap entries in the round.", "count"),
    _field("handovers", "integer", "round_end: handovers in the round.", "count"),
    _field("alarms", "integer", "round_end: alarms in the round.", "count"),
    _field("robot_actions", "integer", "round_end: robot actions in the round.", "count"),
    _field("human_actions", "integer", "round_end: participant actions in the round.", "count"),
    _field("alarm_pending", "boolean", "round_end: an alarm was still unanswered when the round ended."),
)
"""Event fields with a column of their own."""

EVENTS = Table("events", "one row per event of a finished round", (
    PARTICIPANT,
    PILOT,
    ROUND,
    CONDITION,
    _c("event", "integer", "Number of the event within its round, from 1, in logged order.",
       source="position in rounds[].events"),
    _c("t", "number", "Time of the event since the round's start.", "s", source="events[].t"),
    _c("type", "category", "What happened (see the event fields for which columns each type fills).",
       allowed=EVENT_TYPES, source="events[].type"),
    *EVENT_FIELDS,
    _c("other", "json", "Event fields without a column of their own, or whose value has another type than "
       "the column's, as a JSON object (empty when there are none): nothing in a log is dropped.",
       nullable=True, source="events[] (the rest)"),
))

TABLES: tuple[Table, ...] = (PARTICIPANTS, ROUNDS, EVENTS)
"""The exported tables, in the order they are written."""


def codebook_dict(fmt: str = "csv") -> dict[str, Any]:
    """codebook.json: every table and column, with the pandas and readr types."""
    return {
        "schema": CODEBOOK_SCHEMA,
        "format": fmt,
        "missing": "empty cell" if fmt == "csv" else "null",
        "booleans": "TRUE / FALSE" if fmt == "csv" else "boolean",
        "datetimes": "ISO-8601, UTC, to the second",
        "text": _text_rule(fmt),
        "tables": {
            t.name: {
                "file": f"{t.name}.{fmt}",
                "rows": t.rows,
                "columns": [c.to_dict() for c in t.columns],
                "pandas_read_csv": t.pandas_options(),
                "readr_col_types": t.r_col_types(),
            }
            for t in TABLES
        },
    }


def _text_rule(fmt: str, markdown: bool = False) -> str:
    """How text cells are written: neutralised for spreadsheets in CSV (the OWASP rule), raw in Parquet."""
    if fmt != "csv":
        return "as recorded"
    names = {"\t": "tab", "\r": "carriage return"}
    q = "`" if markdown else ""
    chars = ", ".join(names.get(c, f"{q}{c}{q}") for c in FORMULA_START)
    return (f"a text cell that begins with {chars} is written with a {q}'{q} before it, so that a spreadsheet "
            "shows it as text instead of running it as a formula; number columns are never changed; remove the "
            f"leading {q}'{q} to get the recorded text (the Parquet export keeps it as recorded)")


def codebook_json(fmt: str = "csv") -> str:
    return json.dumps(codebook_dict(fmt), indent=2, ensure_ascii=False) + "\n"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _allowed(c: Column) -> str:
    if c.allowed is None:
        return ""
    return ", ".join(f"`{v}`" for v in c.allowed)


def codebook_markdown(fmt: str = "csv") -> str:
    """codebook.md: a table of columns per file, and how to read the files."""
    missing = "an empty cell" if fmt == "csv" else "null"
    lines = [
        "# Codebook of the exported study data",
        "",
        f"Files: {', '.join(f'`{t.name}.{fmt}`' for t in TABLES)}. A missing value is {missing}; booleans are "
        "`TRUE` / `FALSE`; times are ISO-8601 in UTC, to the second. `robot` names the robot-initiated "
        "condition, `human` the human-initiated one. A `category` column holds one of the allowed values "
        "(a log written by another tool may hold other text; it is exported as it is). A `json` column holds "
        "a JSON value as text.",
        "",
    ]
    if fmt == "csv":
        lines += [
            f"Text safe to open in a spreadsheet: {_text_rule(fmt, markdown=True)}.",
            "",
            "Reading with the right types (the same dtypes are in `codebook.json`):",
            "",
            "```python",
            "import json, pandas as pd",
            "book = json.load(open('codebook.json'))['tables']",
            "rounds = pd.read_csv('rounds.csv', **book['rounds']['pandas_read_csv'])",
            "```",
            "",
            "Numbers are written as the shortest text that reads back as the same float; pandas 3 reads them "
            "exactly, pandas 2 does with `float_precision='round_trip'` added.",
            "",
            "```r",
            "book <- jsonlite::fromJSON('codebook.json')$tables",
            "rounds <- readr::read_csv('rounds.csv', col_types = book$rounds$readr_col_types)",
            "```",
            "",
        ]
    for t in TABLES:
        lines += [f"## `{t.name}.{fmt}`: {t.rows}", "",
                  "| column | type | unit | allowed values | meaning | from the session record |",
                  "|---|---|---|---|---|---|"]
        for c in t.columns:
            kind = c.type + (", may be empty" if c.nullable else "")
            lines.append(f"| `{c.name}` | {kind} | {_cell(c.unit or '')} | {_cell(_allowed(c))} | "
                         f"{_cell(c.meaning)} | {_cell(f'`{c.source}`' if c.source else '')} |")
        lines.append("")
    return "\n".join(lines)
