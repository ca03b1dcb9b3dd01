"""The journal's times against what a real terminal saw: a `handover study` round under a pseudo-terminal.

The test is the participant: it answers each bell with an arrow key and
notes, on CLOCK_MONOTONIC (shared with the app), when it wrote each key,
when each byte of the app's output reached it and when each journal line
first appeared. The journal's round times, put on that clock with the
round's anchor, must fit causally: a key is not stamped before it was
written; no stamp is later than the line that carries it; a bell does not
reach the terminal before its alarm happened. No bound here depends on how
busy the machine is (bench_timing.py measures how close the stamps are).
"""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
from pty_session import EXE, Terminal, kinds

from core.sim.policyfile import save_policy
from core.study.wakeup import ask_slice, threads_with_slice

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs a Linux pseudo-terminal")

BELL = re.compile(rb"\x1b\][^\x07\x1b]*(?:\x07|\x1b\\)|\x07")
"""A bell, or an OSC sequence (which may end in a BEL that rings nothing)."""
SLACK_NS = 5_000
"""Rounding of the journal's times (a microsecond) and of the float round clock: not a scheduling allowance."""
ARROWS = {"L": b"\x1b[D", "R": b"\x1b[C", "F": b"\x1b[A"}


class Follower(threading.Thread):
    """Reads the journal as it grows and notes when each line first appeared."""

    def __init__(self, path: Path) -> None:
        super().__init__(daemon=True)
        self.path = path
        self.seen: list[tuple[int, dict]] = []
        self.stop = threading.Event()

    def run(self) -> None:
        done = 0
        buffer = b""
        while not self.stop.is_set():
            try:
                with self.path.open("rb") as fh:
                    fh.seek(done)
                    chunk = fh.read()
            except FileNotFoundError:
                chunk = b""
            now = time.monotonic_ns()
            done += len(chunk)
            buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            self.seen.extend((now, json.loads(line)) for line in lines if line.strip())
            time.sleep(0.002)


def bell_offsets(out: bytearray, start: int) -> list[int]:
    """Where the terminal's bells are in `out` from `start` on (Textual also ends OSC sequences with a BEL)."""
    return [m.start() for m in BELL.finditer(bytes(out), start) if m.group() == b"\x07"]


def wait(predicate, term: Terminal, what: str) -> None:
    term.wait_for(predicate, 90, what)  # a guard against a hung child, not a timing assertion


def test_the_journal_times_are_what_the_terminal_saw(tmp_path, policy):
    policy_file = save_policy(policy, tmp_path / "policy.npz")
    sessions = tmp_path / "sessions"
    journal = sessions / "P01.jsonl"
    argv = [str(EXE), "study", "--participant", "P01", "--sessions-dir", str(sessions), "--order", "robot,human",
            "--pilot", "--set", "study.round_s=4", "--set", "study.alarm_beeps=1", "--set", "study.alarm_interval_s=1",
            "--set", "handover.fraction=0.9", "--set", f"study.policy={policy_file}"]
    term = Terminal(argv, tmp_path, tmp_path / "cache", size=(120, 40))
    follower = Follower(journal)
    follower.start()
    try:
        wait(lambda: b"Policy ready" in term.out, term, "the start screen")
        term.press(b"\r")
        wait(lambda: "onboarding_start" in kinds(journal), term, "the instructions")
        while "practice_start" not in kinds(journal):
            mark = len(term.out)
            term.press(b"\r")
            wait(lambda m=mark: len(term.out) > m or "practice_start" in kinds(journal), term, "the next page")
        term.press(b"n")
        wait(lambda: "practice_end" in kinds(journal), term, "the practice's end")
        mark = len(term.out)
        wait(lambda: b"Round 1 of 2:" in term.out[mark:], term, "the ready screen")
        term.press(b"\r")
        wait(lambda: "round_start" in kinds(journal), term, "round 1")
        answered, keys = 0, []
        while "round_end" not in kinds(journal):
            bells = len(bell_offsets(term.out, mark))
            if bells > answered:
                answered = bells
                time.sleep(0.15)  # a quick participant
                key = "LRF"[len(keys) % 3]
                keys.append(key)
                term.press(ARROWS[key])
            time.sleep(0.005)
            assert term.proc.poll() is None, term.text()[-2000:]
        wait(lambda: any(e.get("kind") == "round_end" for _, e in follower.seen), term, "the follower")
        short_slices = threads_with_slice(term.proc.pid)
        os.killpg(term.proc.pid, signal.SIGTERM)
    finally:
        term.finish()
        follower.stop.set()
        follower.join(timeout=5)

    # The input and the output thread asked the kernel for short time slices (where it gives them, 6.12+).
    probe: list[bool] = []
    prober = threading.Thread(target=lambda: probe.append(ask_slice()))
    prober.start()
    prober.join(5)
    assert short_slices == (2 if probe[0] else 0)

    entries = [e for _, e in follower.seen]
    seen_ns = [t for t, _ in follower.seen]
    events = [(i, e["event"]) for i, e in enumerate(entries) if e.get("kind") == "event" and e.get("round") == 0]
    start = next(ev for _, ev in events if ev["type"] == "round_start")
    origin = start["clock"]["monotonic_ns"]

    def at(t: float) -> int:
        return origin + round(t * 1e9)

    # The anchor was taken after the Enter that started the round, and before its line was written.
    enter_ns = next(t for t, b in reversed(term.writes) if b == b"\r")
    assert enter_ns <= origin <= seen_ns[events[0][0]]

    # Keys: one human_action per key written in the round, in order, each stamped between its write and its line;
    # only a key that came as the round ended (its last alarm still waiting) may have found it over.
    round_end = next(ev for _, ev in events if ev["type"] == "round_end")
    arrow_writes = [(t, b) for t, b in term.writes if t >= origin and b in ARROWS.values()]
    answers = [(i, ev) for i, ev in events if ev["type"] == "human_action"]
    assert len(arrow_writes) - len(answers) in ((0, 1) if round_end["alarm_pending"] else (0,))
    arrow_writes = arrow_writes[:len(answers)]
    assert [ARROWS[ev["action"]] for _, ev in answers] == [b for _, b in arrow_writes]
    for (line, ev), (written, _) in zip(answers, arrow_writes, strict=True):
        assert written - SLACK_NS <= at(ev["t"]) <= seen_ns[line]

    # Alarms: every ring reached the terminal once, after the alarm happened; each one's bell was stamped.
    alarms = [(i, ev) for i, ev in events if ev["type"] == "alarm"]
    bels = bell_offsets(term.out, mark)
    assert len(bels) == len(alarms) > 0
    stamps: dict[int, dict[str, tuple[int, float]]] = {}  # event position -> field -> (line seen, value)
    for i, e in enumerate(entries):
        if e.get("kind") == "event_times":
            for key in ("t_shown", "t_bell"):
                for number in e["events"] if key in e else ():
                    stamps.setdefault(number, {})[key] = (seen_ns[i], e[key])
    positions = {line: n for n, (line, _) in enumerate(events)}
    for (line, alarm), offset in zip(alarms, bels, strict=True):
        assert at(alarm["t"]) - SLACK_NS <= term.arrival_ns(offset)
        stamp_seen, t_bell = stamps[positions[line]]["t_bell"]
        assert alarm["t"] <= t_bell and at(t_bell) <= stamp_seen + SLACK_NS
    # An alarm raised at the spawn is not on the screen before the round's first frame: its bell follows that frame.
    at_spawn = [line for line, alarm in alarms if alarm["t"] == 0.0]
    assert at_spawn, "the round's start state is flagged (handover.fraction=0.9): its spawn alarms"
    for line in at_spawn:
        times = stamps[positions[line]]
        assert times["t_shown"][1] <= times["t_bell"][1]
    # The answers count from the bells: the logged latency is the key's stamp minus its alarm's t_bell.
    bell_of = {}
    waiting = None
    for line, ev in events:
        if ev["type"] == "alarm" and not ev["repeat"]:
            waiting = positions[line]
        elif ev["type"] == "human_action" and waiting is not None:
            bell_of[line] = stamps[waiting]["t_bell"][1]
            waiting = None
    for line, ev in answers:
        if ev.get("latency_from") == "bell":
            assert ev["latency_s"] == pytest.approx(ev["t"] - bell_of[line], abs=2e-6)
    assert any(ev.get("latency_from") == "bell" for _, ev in answers)

    # Robot steps: processed at or after their due time, on the robot's 2 Hz grid, their frames stamped after.
    steps = [ev for _, ev in events if ev["type"] == "robot_action"]
    for ev in steps:
        assert ev["t"] >= ev["t_due"] and round(ev["t_due"] * 2, 6).is_integer()
    for position, times in stamps.items():
        if "t_shown" in times:
            seen, t_shown = times["t_shown"]
            assert events[position][1]["t"] <= t_shown and at(t_shown) <= seen + SLACK_NS
    assert any("t_shown" in times for times in stamps.values())
    assert round_end["t_due"] == 4.0 and round_end["t"] >= 4.0
