"""Following a session journal while the study writes it, read-only.

`JournalFollower` reads only the bytes appended since its last look (it
keeps the offset; the file is opened read-only for each read and closed
again, so the writer and its lock are never disturbed). A last line without
its newline is the writer in the middle of a line (or a crash): it is kept
back until the newline comes. A file that got shorter or was replaced (a new
inode) is read again from its start, and the reader is told (`reset`).

`LiveJournal` turns the entries into the session as it stands: the header,
the rounds that ended (with their counters), every attempt at a round, the
round in progress with its events so far, the surveys answered, and whether
the writer closed it. It is the incremental twin of
`core.study.session.rebuild_from_journal` (the tests check they agree).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.errors import InputError
from core.files import parse_json
from core.study.replay import RoundTimeline
from core.study.replay_log import make_timeline

HEAD_BYTES = 256
"""The journal's first bytes, compared at every read: a file rewritten in place under the same name (and
grown past the last offset) shows up as a different start."""
READ_CHUNK = 4 << 20
"""Most bytes read in one poll (a huge journal is taken in over several polls)."""
MAX_LINE = 4 << 20
"""A line longer than this without a newline is not a journal line: skipped."""


@dataclass
class Poll:
    """What one look at a journal found."""

    entries: list[dict] = field(default_factory=list)
    """Entries completed since the last look."""
    reset: bool = False
    """The file was truncated or replaced: reading started again from its start (forget what came before)."""
    missing: bool = False
    """The file is gone (or unreadable)."""
    bad_lines: int = 0
    """Lines that were not journal entries (skipped)."""


class JournalFollower:
    """New complete lines of a journal, as they are appended."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.offset = 0
        """Bytes of the file consumed (complete lines, plus the partial tail held in `_tail`)."""
        self._tail = b""
        self._head = b""
        self._ino: tuple[int, int] | None = None
        self._skipping = False
        self.bad_lines = 0
        """Lines skipped so far (not JSON, or not an entry)."""
        self.reads = 0
        """Reads of the file so far (each reads only new bytes)."""
        self.bytes_read = 0
        """Bytes of new lines read so far (each byte of the file once, unless it was rewritten)."""
        self.check_bytes = 0
        """Bytes of the file's start read again to check it is still the same file (`HEAD_BYTES` a read)."""

    @property
    def pending_bytes(self) -> int:
        """Bytes of a line still waiting for its newline."""
        return len(self._tail)

    def poll(self) -> Poll:
        out = Poll()
        try:
            st = os.stat(self.path)
        except OSError:
            out.missing = True
            return out
        ino = (st.st_dev, st.st_ino)
        if self._ino is not None and (ino != self._ino or st.st_size < self.offset):
            self.offset, self._tail, self._head, self._skipping = 0, b"", b"", False
            out.reset = True
        self._ino = ino
        if st.st_size <= self.offset:
            return out
        try:
            fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
        except OSError:
            out.missing = True
            return out
        try:
            # Still the same file? (It may have been replaced between the stat and the open.)
            fst = os.fstat(fd)
            same_start = True
            if self._head:
                self.check_bytes += len(self._head)
                same_start = os.pread(fd, len(self._head), 0) == self._head
            if (fst.st_dev, fst.st_ino) != self._ino or not same_start:
                self._ino = (fst.st_dev, fst.st_ino)
                self.offset, self._tail, self._head, self._skipping = 0, b"", b"", False
                out.reset = True
            data = os.pread(fd, min(READ_CHUNK, max(0, fst.st_size - self.offset)), self.offset)
            if len(self._head) < HEAD_BYTES and self.offset < HEAD_BYTES:
                self._head = (self._head + data)[:HEAD_BYTES]
        except OSError:
            out.missing = True
            return out
        finally:
            os.close(fd)
        self.reads += 1
        self.bytes_read += len(data)
        self.offset += len(data)
        self._take(self._tail + data, out)
        return out

    def _take(self, data: bytes, out: Poll) -> None:
        pieces = data.split(b"\n")
        tail = pieces.pop()
        for piece in pieces:
            if self._skipping:  # the rest of an over-long line
                self._skipping = False
                continue
            if not piece.strip():
                continue
            try:
                entry = parse_json(piece.decode("utf-8"), self.path)
            except (UnicodeDecodeError, InputError, RecursionError):
                entry = None
            if isinstance(entry, dict) and "kind" in entry:
                out.entries.append(entry)
            else:
                self.bad_lines += 1
                out.bad_lines += 1
        if len(tail) > MAX_LINE:
            self.bad_lines += 1
            out.bad_lines += 1
            self._skipping, tail = True, b""
        self._tail = tail


@dataclass
class LiveJournal:
    """A session as its journal stands (fed entry by entry)."""

    header: dict | None = None
    """The header entry (None until read)."""
    attempts: list[RoundTimeline] = field(default_factory=list)
    """Every attempt at a round that is over (ended or aborted), in journal order."""
    current: dict | None = None
    """The round in progress: index, condition, controller, events, attempt, started_at; or None."""
    rounds_ended: dict[int, dict] = field(default_factory=dict)
    """Round index -> counters of the rounds that ended (a replayed round: its last ending)."""
    surveyed: set[int] = field(default_factory=set)
    """Rounds whose TLX and SUS are in."""
    final_survey: bool = False
    """The final survey is in."""
    closed: bool = False
    """The last entry is the writer's close (nothing came after it)."""
    complete: bool = False
    """Closed as complete."""
    entries: int = 0
    """Entries read."""
    last_kind: str | None = None
    """Kind of the last entry (a note such as `practice_start` says where the session stands)."""
    broken: str | None = None
    """Why the journal cannot be read as a session (no header first), or None."""
    round_changes: int = 0
    """Goes up at every round start and every round that is over (the round to show changed)."""

    def feed(self, entries: list[dict]) -> list[dict]:
        """Apply entries; returns the events added to the round in progress."""
        added: list[dict] = []
        for entry in entries:
            self.entries += 1
            kind = entry.get("kind")
            if self.header is None:
                if kind != "header":
                    self.broken = "the journal does not start with a session header"
                    continue
                self.header = entry
                continue
            self.last_kind = kind if isinstance(kind, str) else None
            self.closed = self.closed and kind == "close"
            if kind == "round_start":
                if self.current is not None:
                    self._close_current("aborted", note="a new round started")
                index = entry.get("index")
                if not isinstance(index, int) or isinstance(index, bool):
                    continue
                attempt = 1 + sum(a.index == index for a in self.attempts)
                controller = entry.get("controller") if isinstance(entry.get("controller"), dict) else {}
                self.round_changes += 1
                sha = entry.get("policy_sha256")
                self.current = {"index": index, "condition": str(entry.get("condition")), "controller": controller,
                                "events": [], "attempt": attempt, "started_at": entry.get("at"),
                                "policy_sha256": sha if isinstance(sha, str) else None}
            elif kind == "event":
                if self.current is not None and entry.get("round") == self.current["index"] \
                        and isinstance(entry.get("event"), dict):
                    self.current["events"].append(entry["event"])
                    added.append(entry["event"])
            elif kind == "round_end":
                if self.current is not None and entry.get("index") == self.current["index"]:
                    record = entry.get("record") if isinstance(entry.get("record"), dict) else {}
                    self.rounds_ended[self.current["index"]] = record
                    self.surveyed.discard(self.current["index"])
                    self._close_current("ended", record)
            elif kind == "round_aborted":
                if self.current is not None:
                    self._close_current("aborted", note=str(entry.get("reason") or ""))
            elif kind == "surveys":
                if isinstance(entry.get("index"), int) and entry["index"] in self.rounds_ended:
                    self.surveyed.add(entry["index"])
            elif kind == "final_survey":
                self.final_survey = True
            elif kind == "close":
                self.closed = True
                self.complete = bool(entry.get("complete"))
        return added

    def _close_current(self, status: str, record: dict | None = None, note: str = "") -> None:
        cur, self.current = self.current, None
        self.round_changes += 1
        self.attempts.append(make_timeline(cur, status, record, note, self.config.get("round_s")))

    def current_timeline(self) -> RoundTimeline | None:
        """The round in progress as a timeline (status `in progress`: its end is not in yet)."""
        if self.current is None:
            return None
        return make_timeline(self.current, "in progress", None, "", self.config.get("round_s"))

    # ---- where the session stands ------------------------------------------------

    @property
    def config(self) -> dict:
        cfg = (self.header or {}).get("config")
        return cfg if isinstance(cfg, dict) else {}

    @property
    def participant(self) -> str | None:
        p = (self.header or {}).get("participant")
        return p if isinstance(p, str) else None

    @property
    def pilot(self) -> bool:
        return bool((self.header or {}).get("pilot"))

    @property
    def condition_order(self) -> list[str]:
        order = (self.header or {}).get("condition_order")
        return [str(c) for c in order] if isinstance(order, list) else []

    def pending(self) -> tuple:
        """What comes next, as `SessionLog.pending` says it: ("round", i), ("surveys", i), ("final_survey",),
        ("done",)."""
        for i in range(len(self.condition_order)):
            if i not in self.rounds_ended:
                return ("round", i)
            if i not in self.surveyed:
                return ("surveys", i)
        return ("done",) if self.final_survey else ("final_survey",)

    def last_attempt(self) -> RoundTimeline | None:
        return self.attempts[-1] if self.attempts else None

    def summary(self) -> dict[str, Any]:
        """Rounds ended, surveyed, final survey, complete: to compare with a rebuilt record."""
        return {"rounds": sorted(self.rounds_ended), "surveyed": sorted(self.surveyed),
                "final_survey": self.final_survey, "complete": self.complete and self.closed}
