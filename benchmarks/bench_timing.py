"""How exact a study round's times are, seen from outside, with N participants on one host.

    .venv/bin/python benchmarks/bench_timing.py [--sessions 1,4,8,12] [--round-s 60] [--seed 0]
    .venv/bin/python benchmarks/bench_timing.py --quick      # N = 1 and 4, 15 s rounds

Each of N `handover study` sessions runs on a pseudo-terminal of its own, as
participants logged in over SSH would, all on this host, with the shipped
study settings (studies/paper.yaml) and a policy trained once beforehand;
one alarm rings one bell here (`study.alarm_beeps=1`), so each BEL on a terminal
is one alarm's ring. This harness is every participant, each in a process of
its own: it reads what each app writes (stamping every read on
CLOCK_MONOTONIC) and types into it (stamping every write). Half the sessions
play the robot-initiated round (they answer each bell with an arrow key after a seeded reaction time of
0.25-0.6 s), half the human-initiated one (Space, three to five arrow keys
0.3-0.6 s apart, Space, a pause); nobody types in a round's last half second. The sessions go through the start screen,
the instructions and the practice on their own and start their rounds
together (with --stagger S: at seeded moments within S seconds); after
round 1 each is stopped (SIGTERM) and its journal read. N = 1 is one
robot-initiated session and then one human-initiated one, each alone on the
host. --repeat K runs K such pairs, and for N > 1 K batches of N, one
after the other with other draws of the participants, and pools them: a
p95 over 27 alarms (one batch of 8) is the second-largest of them.

Printed per N (pooled over the sessions; median / p95 / max, in ms):
- key -> stamp: a key's journal time (its round `t` on the round's clock
  anchor) minus the moment this process began writing it;
- alarm due -> BEL: the moment the bell arrived here minus the alarm's
  scheduled time (`t_due`);
- |BEL - t_bell|: the bell's arrival here against the app's `t_bell`;
- |latency error|: the journaled `latency_s` against bell-arrival-to-key-write
  measured here;
- step lateness: a robot step's `t` minus its `t_due`; step interval: time
  between consecutive steps of the robot's clock (nominal 500 ms);
- key -> frame: a key's `t_shown` minus its `t` (in the app);
- CPU (% of one core, over the round) and memory per session at the round's
  end: resident (RSS, counting shared libraries in full) and proportional
  (PSS, shared pages split between the processes that share them), in MB;
- longest collection: the longest garbage collection inside the round (the
  journal's `collector` entry), wall time;
- lost: keys written (before the round's end) without a journal event, BELs
  without an alarm (or alarms without a BEL), alarms without `t_bell`, robot
  steps that changed the screen without `t_shown`; keys written and bells
  read after the round had ended (on the survey screen) are counted apart.

The harness's reading and typing threads ask for priority over the apps
(real-time, else nice -10, where the user may raise priorities) so that its
own delays stay out of the figures; the report says whether they got it.
Figures depend on what else the host runs: take them on a quiet machine.
Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import multiprocessing
import os
import pty
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import termios
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.study.wakeup import SLICE_S, ask_slice, threads_with_slice

ROOT = Path(__file__).resolve().parent.parent
EXE = Path(sys.executable).parent / "handover"

KEYS = {"L": b"\x1b[D", "R": b"\x1b[C", "F": b"\x1b[A", "space": b" "}
"""What this participant types: the arrow keys (the robot's L, R, F) and Space."""
BELL = re.compile(rb"\x1b\][^\x07\x1b]*(?:\x07|\x1b\\)|\x07")
"""A bell, or an OSC sequence (Textual ends some, such as the pointer shape, with a BEL that rings nothing)."""
KEY_EVENTS = {"human_action": None, "take_control": "space", "return_control": "space"}
NAV_TIMEOUT_S = 240.0
"""Guard against a session that hangs while getting to its round (not a measurement)."""


HARNESS_SWITCH_S = 0.0002
"""This process's thread switch interval (see main)."""


HARNESS_NICE = -10
"""The niceness this process's reading and typing threads ask for where real-time priority is refused."""
HARNESS_FIFO = 10
"""The real-time priority (SCHED_FIFO) these threads ask for first (see raise_priority)."""
RAISED: list[str] = []
"""What each harness thread got: "fifo", "nice" or "" (the default)."""
SHORT: list[bool] = []
"""Whether each harness thread got a short time slice (core.study.wakeup)."""


def raise_priority() -> None:
    """Give the calling thread (and only it: the apps keep the default) priority over the apps it measures.

    The harness is the instrument: a reader thread the host keeps off the CPU while the apps draw stamps a
    bell late, and that delay would be counted as the app's. First real-time priority (SCHED_FIFO: a woken
    thread runs at once, before any app thread; these threads only block on a terminal or sleep to the next
    key, so they never hold a core), else a lower niceness. Both need privileges (root, CAP_SYS_NICE or an
    rtprio limit); without them the thread keeps the default and the figures include the harness's delays.
    """
    tid = threading.get_native_id()
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(HARNESS_FIFO))
    except OSError:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, HARNESS_NICE)
        except OSError:
            RAISED.append("")
        else:
            RAISED.append("nice")
    else:
        RAISED.append("fifo")
    # The same short time slice as the apps' stamping threads (it counts where real-time priority was refused).
    SHORT.append(ask_slice())


def now_ns() -> int:
    return time.monotonic_ns()


@dataclass
class Written:
    key: str
    start_ns: int
    end_ns: int


@dataclass
class Session:
    """One participant: a `handover study` on a pty, what it wrote and what was typed into it."""

    index: int
    condition: str
    folder: Path
    argv: list[str]
    env: dict
    size: tuple[int, int]
    rng: np.random.Generator
    out: bytearray = field(default_factory=bytearray)
    reads: list[tuple[int, int]] = field(default_factory=list)
    """(monotonic ns the read returned, length of the output after it)."""
    bells: list[int] = field(default_factory=list)
    """Monotonic ns of the read that brought each bell."""
    writes: list[Written] = field(default_factory=list)
    error: str = ""
    round_s: float = 60.0
    start_delay_s: float = 0.0
    """How long after the others' go this participant presses Enter (--stagger)."""
    last_key_ns: int = 0
    ended_ns: int = 0
    """When this side saw the round's end in the journal (keys and bells after it are the next screen's)."""
    played_from: int = 0
    """Index in `writes` of the first key of the round (the ones before found the way there)."""
    pss_mb: float = 0.0
    _scanned: int = 0
    _journal_read: int = 0
    _journal_rest: bytes = b""
    _entries: list[dict] = field(default_factory=list)
    cpu_s: float = 0.0
    wall_s: float = 0.0
    rss_mb: float = 0.0
    hwm_mb: float = 0.0
    short_slices: int = 0
    """How many of the app's threads run with the stamping threads' short time slice (read in /proc)."""

    @property
    def journal(self) -> Path:
        return self.folder / "sessions" / f"P{self.index + 1:02d}.jsonl"

    def start(self) -> None:
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", self.size[1], self.size[0], 0, 0))
        self.proc = subprocess.Popen(self.argv, stdin=slave, stdout=slave, stderr=slave, env=self.env,
                                     cwd=self.folder, start_new_session=True)
        os.close(slave)
        self._bell_wait = threading.Condition()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        raise_priority()
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except OSError:
                return
            t = now_ns()
            if not chunk:
                return
            # An OSC sequence may be split between reads: look again from the last complete escape on.
            start = max(0, len(self.out) - 256)
            self.out.extend(chunk)
            self.reads.append((t, len(self.out)))
            found = [start + m.start() for m in BELL.finditer(bytes(self.out[start:]))
                     if m.group() == b"\x07" and start + m.start() >= self._scanned]
            self._scanned = len(self.out)
            if found:
                with self._bell_wait:
                    self.bells.extend([t] * len(found))
                    self._bell_wait.notify_all()

    def press(self, key: str) -> None:
        start = now_ns()
        os.write(self.master, KEYS.get(key, key.encode()))
        self.writes.append(Written(key, start, now_ns()))

    def entries(self) -> list[dict]:
        """The journal's entries so far (read on from where the last call stopped)."""
        try:
            with self.journal.open("rb") as fh:
                fh.seek(self._journal_read)
                chunk = fh.read()
        except FileNotFoundError:
            return self._entries
        self._journal_read += len(chunk)
        self._journal_rest += chunk
        *lines, self._journal_rest = self._journal_rest.split(b"\n")
        for line in lines:
            try:
                self._entries.append(json.loads(line))
            except json.JSONDecodeError:
                pass
        return self._entries

    def kinds(self) -> list[str]:
        return [e.get("kind", "") for e in self.entries()]

    def wait(self, predicate, what: str, timeout: float = NAV_TIMEOUT_S) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            if self.proc.poll() is not None:
                raise RuntimeError(f"session {self.index + 1} exited ({self.proc.returncode}) waiting for {what}")
            time.sleep(0.02)
        raise RuntimeError(f"session {self.index + 1}: timed out waiting for {what}")

    def seen(self, text: str, after: int = 0) -> bool:
        return text.encode() in self.out[after:]

    def to_ready_screen(self) -> None:
        self.wait(lambda: self.seen("Policy ready"), "the start screen")
        time.sleep(0.2)
        self.press("\r")
        self.wait(lambda: "onboarding_start" in self.kinds(), "the instructions")
        page = 2
        while "practice_start" not in self.kinds():
            mark = len(self.out)
            self.press("\r")
            self.wait(lambda m=mark, p=page: self.seen(f"Page {p} of", m) or "practice_start" in self.kinds(),
                      "the next page")
            page += 1
        mark = len(self.out)
        time.sleep(0.3)
        self.press("n")
        self.wait(lambda: "practice_end" in self.kinds(), "the practice's end")
        self.wait(lambda: self.seen("Round 1 of 2:", mark), "the ready screen")

    def cpu_ticks(self) -> float:
        try:
            fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            return 0.0
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def memory(self) -> None:
        try:
            status = Path(f"/proc/{self.proc.pid}/status").read_text()
        except (FileNotFoundError, ProcessLookupError):
            return
        for line in status.splitlines():
            if line.startswith("VmRSS:"):
                self.rss_mb = int(line.split()[1]) / 1024
            elif line.startswith("VmHWM:"):
                self.hwm_mb = int(line.split()[1]) / 1024
        self.short_slices = threads_with_slice(self.proc.pid, SLICE_S)
        try:
            rollup = Path(f"/proc/{self.proc.pid}/smaps_rollup").read_text()
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            return
        for line in rollup.splitlines():
            if line.startswith("Pss:"):
                self.pss_mb = int(line.split()[1]) / 1024

    def play(self, go: threading.Event) -> None:
        """Start the round with the others and play it until the journal says it ended."""
        raise_priority()
        go.wait()
        if self.start_delay_s > 0:
            time.sleep(self.start_delay_s)
        self.press("\r")
        self.played_from = len(self.writes)
        self.wait(lambda: self._anchor() is not None, "round 1")
        # No key in the round's last half second: one read after the end would find the round over.
        self.last_key_ns = int(self._anchor()) + round((self.round_s - 0.5) * 1e9)
        cpu0, wall0 = self.cpu_ticks(), time.monotonic()
        if self.condition == "robot":
            self._answer_bells()
        else:
            self._drive()
        self.wait(lambda: "round_end" in self.kinds(), "the round's end")
        self.ended_ns = now_ns()
        self.wall_s = time.monotonic() - wall0
        self.cpu_s = self.cpu_ticks() - cpu0
        self.memory()

    def _anchor(self) -> int | None:
        for e in self.entries():
            event = e.get("event") if e.get("kind") == "event" else None
            if isinstance(event, dict) and event.get("type") == "round_start" and "clock" in event:
                return int(event["clock"]["monotonic_ns"])
        return None

    def _ended(self) -> bool:
        return ("round_end" in self.kinds() or self.proc.poll() is not None
                or now_ns() >= self.last_key_ns)

    def _answer_bells(self) -> None:
        answered = 0
        while not self._ended():
            with self._bell_wait:
                self._bell_wait.wait_for(lambda seen=answered: len(self.bells) > seen, timeout=0.2)
                bells = len(self.bells)
            if bells > answered:
                answered = bells
                time.sleep(float(self.rng.uniform(0.25, 0.6)))
                self.press(str(self.rng.choice(["L", "R", "F"])))

    def _drive(self) -> None:
        while not self._ended():
            time.sleep(float(self.rng.uniform(0.8, 1.6)))
            if self._ended():
                return
            self.press("space")
            for _ in range(int(self.rng.integers(3, 6))):
                time.sleep(float(self.rng.uniform(0.3, 0.6)))
                if self._ended():
                    return
                if not self._stuck():
                    self.press(str(self.rng.choice(["L", "R", "F"])))
            time.sleep(float(self.rng.uniform(0.3, 0.6)))
            self.press("space")

    def _stuck(self) -> bool:
        """The robot serves a trap penalty (arrow keys would be ignored): as far as the journal says by now."""
        events = [e["event"] for e in self.entries() if e.get("kind") == "event"]
        traps = [e for e in events if e.get("type") == "trap"]
        if not traps:
            return False
        last = traps[-1]
        after = events[events.index(last) + 1:]
        return not any(e.get("type") == "spawn" for e in after)

    def stop(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        try:
            os.close(self.master)
        except OSError:
            pass
        self.reader.join(timeout=5)


# ---- what the journals say ------------------------------------------------------------------


@dataclass
class Figures:
    key_stamp: list[float] = field(default_factory=list)
    due_bel: list[float] = field(default_factory=list)
    bel_tbell: list[float] = field(default_factory=list)
    latency_error: list[float] = field(default_factory=list)
    step_late: list[float] = field(default_factory=list)
    step_interval: list[float] = field(default_factory=list)
    key_frame: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    rss: list[float] = field(default_factory=list)
    pss: list[float] = field(default_factory=list)
    short_slices: list[int] = field(default_factory=list)
    collector_ms: list[float] = field(default_factory=list)
    collector_cpu_ms: list[float] = field(default_factory=list)
    lost: dict[str, int] = field(default_factory=lambda: dict.fromkeys(
        ("keys", "bells", "t_bell", "t_shown", "sessions"), 0))
    notes: list[str] = field(default_factory=list)
    after_end: int = 0
    """Keys written and bells read after the round had ended (the survey screen's): not counted."""


def round_events(entries: list[dict]) -> tuple[list[dict], dict | None, dict | None]:
    """Round 1's events, its round_end record and its collector entry, from a journal."""
    events = [e["event"] for e in entries if e.get("kind") == "event" and e.get("round") == 0]
    times: dict[int, dict] = {}
    for e in entries:
        if e.get("kind") == "event_times" and e.get("round") == 0:
            for number in e.get("events", ()):
                times.setdefault(int(number), {}).update({k: v for k, v in e.items() if k.startswith("t_")})
    for i, extra in times.items():
        if 0 <= i < len(events):
            events[i] = {**events[i], **extra}
    end = next((e for e in entries if e.get("kind") == "round_end"), None)
    collector = next((e for e in entries if e.get("kind") == "collector"), None)
    return events, end, collector


def analyse(session: Session, fig: Figures) -> None:
    events, end, collector = round_events(session.entries())
    start = next((e for e in events if e.get("type") == "round_start"), None)
    if start is None or "clock" not in start or end is None:
        fig.lost["sessions"] += 1
        fig.notes.append(f"session {session.index + 1}: no complete round 1 with a clock anchor {session.error}")
        return
    origin = int(start["clock"]["monotonic_ns"])

    def at(t: float) -> int:
        return origin + round(float(t) * 1e9)

    ms = 1e-6
    # Keys: each journal event a key caused, matched in order to the writes of the same key.
    round_end = next((e for e in events if e.get("type") == "round_end"), None)
    end_ns = at(round_end["t"]) if round_end is not None else session.ended_ns
    played = [w for w in session.writes[session.played_from:] if w.key in KEYS]
    writes = [w for w in played if w.start_ns < end_ns]  # a key written after the end finds it over
    fig.after_end += len(played) - len(writes)
    w = 0
    matched: list[tuple[dict, Written]] = []
    for e in events:
        if e.get("type") not in KEY_EVENTS:
            continue
        want = KEY_EVENTS[e["type"]] or e.get("action")
        while w < len(writes) and writes[w].key != want:
            w += 1
        if w == len(writes):
            break
        matched.append((e, writes[w]))
        w += 1
    fig.lost["keys"] += len(writes) - len(matched)
    for e, wr in matched:
        fig.key_stamp.append((at(e["t"]) - wr.start_ns) * ms)
        if "t_shown" in e:
            fig.key_frame.append((e["t_shown"] - e["t"]) * 1e3)
    # Bells: one BEL per ring (alarm_beeps=1), in order.
    alarms = [e for e in events if e.get("type") == "alarm"]
    bells = [b for b in session.bells if b <= session.ended_ns]  # later ones ring on the next screen
    fig.after_end += len(session.bells) - len(bells)
    fig.lost["bells"] += abs(len(bells) - len(alarms))
    by_alarm = {}
    for alarm, bel in zip(alarms, bells, strict=False):
        by_alarm[id(alarm)] = bel
        fig.due_bel.append((bel - at(alarm.get("t_due", alarm["t"]))) * ms)
        if "t_bell" in alarm:
            fig.bel_tbell.append(abs(bel - at(alarm["t_bell"])) * ms)
        else:
            fig.lost["t_bell"] += 1
    # Latency: the answer's logged latency against bell arrival -> key write, both seen from here.
    waiting = None
    written = {id(e): wr for e, wr in matched}
    for e in events:
        if e.get("type") == "alarm" and not e.get("repeat"):
            waiting = e
        elif e.get("type") == "human_action" and "latency_s" in e and waiting is not None:
            bel, wr = by_alarm.get(id(waiting)), written.get(id(e))
            if bel is not None and wr is not None:
                fig.latency_error.append(abs(e["latency_s"] * 1e9 - (wr.start_ns - bel)) * ms)
            waiting = None
    # Robot steps.
    steps = [e for e in events if e.get("type") == "robot_action"]
    for a, b in zip(steps, steps[1:], strict=False):
        if abs(b["t_due"] - a["t_due"] - 0.5) < 1e-6:
            fig.step_interval.append((b["t"] - a["t"]) * 1e3)
    for e in steps:
        fig.step_late.append((e["t"] - e["t_due"]) * 1e3)
        if "t_shown" not in e and e["state_from"] != e["state_to"]:
            fig.lost["t_shown"] += 1
    if session.wall_s > 0:
        fig.cpu.append(100.0 * session.cpu_s / session.wall_s)
    fig.rss.append(session.rss_mb)
    fig.pss.append(session.pss_mb)
    fig.short_slices.append(session.short_slices)
    if collector is not None:
        fig.collector_ms.append(float(collector.get("longest_ms", 0.0)))
        fig.collector_cpu_ms.append(float(collector.get("longest_cpu_ms", 0.0)))


def spread(values: list[float]) -> str:
    if not values:
        return "      -"
    a = np.asarray(values, dtype=float)
    return f"{np.median(a):7.1f} {np.percentile(a, 95):7.1f} {a.max():7.1f}"


def report(n: int, fig: Figures, load: tuple[float, float, float]) -> None:
    print(f"\nN = {n} sessions   (host load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})")
    print(f"  {'':28s} {'median':>7s} {'p95':>7s} {'max':>7s}   samples")
    rows = (("key -> stamp (ms)", fig.key_stamp), ("alarm due -> BEL (ms)", fig.due_bel),
            ("|BEL - t_bell| (ms)", fig.bel_tbell), ("|latency error| (ms)", fig.latency_error),
            ("step lateness (ms)", fig.step_late), ("step interval (ms)", fig.step_interval),
            ("key -> frame, in app (ms)", fig.key_frame), ("longest collection (ms)", fig.collector_ms),
            ("  its CPU time (ms)", fig.collector_cpu_ms),
            ("CPU per session (% core)", fig.cpu), ("resident memory (MB)", fig.rss),
            ("proportional memory (MB)", fig.pss))
    for name, values in rows:
        print(f"  {name:28s} {spread(values)}   {len(values)}")
    lost = ", ".join(f"{k} {v}" for k, v in fig.lost.items())
    print(f"  lost: {lost}   (keys and bells after the round's end, not counted: {fig.after_end})")
    fifo, nice = RAISED.count("fifo"), RAISED.count("nice")
    denied = ("" if fifo + nice == len(RAISED)
              else " (needs root or CAP_SYS_NICE; the others' delays are in the figures)")
    print(f"  harness threads given priority: real-time (SCHED_FIFO {HARNESS_FIFO}) {fifo}, nice {HARNESS_NICE} "
          f"{nice}, of {len(RAISED)}{denied}")
    short = fig.short_slices
    print(f"  short time slices ({SLICE_S * 1e3:g} ms): harness threads {sum(SHORT)} of {len(SHORT)}; "
          f"app threads per session {min(short, default=0)}-{max(short, default=0)}"
          + ("" if min(short, default=0) >= 2 else " (not both stamping threads: a kernel before Linux 6.12?)"))
    RAISED.clear()
    SHORT.clear()
    for note in fig.notes:
        print(f"  note: {note}")


# ---- running ----------------------------------------------------------------------------------


def prepare(root: Path, seed: int) -> Path:
    policy = root / "policy.npz"
    subprocess.run([str(EXE), "train", "--seed", str(seed), "--out", str(policy), "--quiet"], check=True,
                   env={**os.environ, "HANDOVER_CACHE": str(root / "cache")})
    return policy


def run(n: int, root: Path, policy: Path, round_s: float, seed: int, size: tuple[int, int],
        stagger_s: float = 0.0, repeat: int = 1) -> Figures:
    """N sessions at once (repeat times, one batch after the other); N = 1 is a robot-initiated session and then
    a human-initiated one, each alone."""
    if n == 1:
        fig = Figures()
        load = os.getloadavg()
        for k in range(repeat):
            for part, condition in enumerate(("robot", "human")):
                where = root / (f"n1-{condition}" + (f"-{k + 1}" if repeat > 1 else ""))
                run_sessions(1, where, policy, round_s, seed, size, fig, first=part, draw=k)
        report(1, fig, load)
        return fig
    fig = Figures()
    load = os.getloadavg()
    for k in range(repeat):
        where = root / (f"n{n}" + (f"-{k + 1}" if repeat > 1 else ""))
        run_sessions(n, where, policy, round_s, seed, size, fig, stagger_s=stagger_s, draw=k)
    report(n, fig, load)
    return fig


def run_sessions(n: int, folder: Path, policy: Path, round_s: float, seed: int, size: tuple[int, int],
                 fig: Figures, first: int = 0, stagger_s: float = 0.0, draw: int = 0) -> None:
    sessions = []
    for i in range(n):
        where = folder / f"s{i + 1}"
        where.mkdir(parents=True)
        condition = "robot" if (i + first) % 2 == 0 else "human"
        order = "robot,human" if condition == "robot" else "human,robot"
        argv = [str(EXE), "study", "--participant", f"P{i + 1:02d}", "--sessions-dir", str(where / "sessions"),
                "--order", order, "--pilot", "--set", f"study.round_s={round_s:g}",
                "--set", "study.alarm_beeps=1", "--set", f"study.policy={policy}"]
        env = {**os.environ, "HANDOVER_CACHE": str(policy.parent / "cache"), "TERM": "xterm-256color"}
        draws = np.random.default_rng([seed, n, i + first] + ([draw] if draw else []))
        sessions.append(Session(i, condition, where, argv, env, size, draws, round_s=round_s))
    # --stagger: each participant starts a seeded while after the first (a lab's participants never press
    # Enter in the same millisecond); 0 starts every round together, the host's worst moment.
    starts = np.random.default_rng([seed, n, 1_000_003] + ([draw] if draw else []))
    delays = starts.uniform(0.0, stagger_s, size=n) if stagger_s > 0 else ()
    for s, delay in zip(sessions, delays, strict=False):
        s.start_delay_s = float(delay)
    # Each participant is a process of its own, with its own interpreter lock: in one process, one
    # participant's reader would wait for the lock while another's parses its journal, and stamp late.
    ctx = multiprocessing.get_context("fork")
    go = ctx.Event()
    running = []
    for s in sessions:
        receive, send = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_participant, args=(s, go, send), daemon=True)
        proc.start()
        send.close()
        running.append((s, proc, receive))
    try:
        for s, _, receive in running:
            _take(s, receive, NAV_TIMEOUT_S + 60, "ready")
        go.set()
        for s, _, receive in running:
            _take(s, receive, NAV_TIMEOUT_S + s.start_delay_s + s.round_s + 120, "done")
    finally:
        for _, proc, receive in running:
            proc.join(timeout=60)
            if proc.is_alive():
                proc.kill()
                proc.join()
            receive.close()
    for s in sessions:
        analyse(s, fig)
        # What this side saw, next to the session's journal (kept with --keep).
        (s.folder / "harness.json").write_text(json.dumps({
            "writes": [[w.key, w.start_ns, w.end_ns] for w in s.writes[s.played_from:]], "bells_read_ns": s.bells}))


SENT_BACK = ("out", "reads", "bells", "writes", "error", "last_key_ns", "ended_ns", "played_from", "pss_mb",
             "cpu_s", "wall_s", "rss_mb", "hwm_mb", "short_slices")
"""What a participant's process sends back of its Session (the rest are its own pty, threads and journal reads)."""


def _guarded(session: Session, work) -> None:
    try:
        work()
    except Exception as exc:  # one session's trouble is reported, the others go on
        session.error = str(exc)


def _participant(session: Session, go, send) -> None:
    """In a participant's own process: get to the round, wait for the go, play it, send back what was seen."""
    RAISED.clear()
    SHORT.clear()
    try:
        try:
            session.start()
            _guarded(session, session.to_ready_screen)
            send.send(("ready", session.error))
            if not session.error:
                _guarded(session, lambda: session.play(go))
        finally:
            session.stop()
    except Exception as exc:  # reported as the session's error, never a hang of the others
        session.error = session.error or str(exc)
    send.send(("done", {name: getattr(session, name) for name in SENT_BACK}, RAISED[:], SHORT[:]))
    send.close()


def _take(session: Session, receive, timeout_s: float, what: str) -> None:
    """Wait for a participant's process to say `what` (ready, or done with what it saw)."""
    while True:
        if not receive.poll(timeout_s):
            session.error = session.error or f"its process said nothing for {timeout_s:.0f} s (waiting for {what})"
            return
        try:
            message = receive.recv()
        except EOFError:
            session.error = session.error or f"its process ended before it was {what}"
            return
        if message[0] == "ready":
            session.error = message[1]
            if what == "ready":
                return
            continue
        _, seen, raised, short = message
        for name, value in seen.items():
            setattr(session, name, value)
        RAISED.extend(raised)
        SHORT.extend(short)
        return


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", default="1,4,8,12", help="comma-separated N (default 1,4,8,12)")
    parser.add_argument("--round-s", type=float, default=60.0, help="round length in seconds (default 60)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the policy and the participants' timing")
    parser.add_argument("--size", default="120x40", help="terminal size COLSxROWS (default 120x40)")
    parser.add_argument("--stagger", type=float, default=0.0, metavar="S",
                        help="start the N rounds at seeded times within S seconds (default 0: all together)")
    parser.add_argument("--repeat", type=int, default=1, metavar="K",
                        help="K batches of N sessions one after the other, with other draws of the participants "
                        "(N = 1: K robot-initiated and K human-initiated sessions); the figures pool them (default 1)")
    parser.add_argument("--quick", action="store_true", help="a short check: N = 1 and 4, 15 s rounds")
    parser.add_argument("--keep", metavar="DIR", help="keep the sessions' folders in DIR (journals, and harness.json: "
                        "the keys written and the bells read, CLOCK_MONOTONIC ns)")
    args = parser.parse_args(argv)
    if sys.platform != "linux":
        print("bench_timing: needs Linux pseudo-terminals and /proc", file=sys.stderr)
        return 2
    # This process is the instrument: each of its reader threads stamps a read once it holds the interpreter lock
    # again, which another thread (a player, a journal being parsed) may keep for Python's switch interval (5 ms
    # by default); 0.2 ms bounds what the harness adds to every figure.
    sys.setswitchinterval(HARNESS_SWITCH_S)
    counts = [1, 4] if args.quick else [int(x) for x in args.sessions.split(",")]
    round_s = 15.0 if args.quick else args.round_s
    cols, rows = (int(v) for v in args.size.lower().split("x"))
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-timing-"))
    root.mkdir(parents=True, exist_ok=True)
    together = "together" if args.stagger <= 0 else f"at seeded moments within {args.stagger:g} s"
    print(f"bench_timing: {os.cpu_count()} cores, rounds of {round_s:g} s started {together}, terminals {cols}x{rows}, "
          f"seed {args.seed}")
    try:
        policy = prepare(root, args.seed)
        for n in counts:
            run(n, root, policy, round_s, args.seed, (cols, rows), args.stagger, args.repeat)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
