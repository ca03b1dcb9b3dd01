"""The study flow: start, onboarding and practice, two rounds with surveys, final survey, end.

StudyApp only orchestrates; every answer and every round event goes through
`core.study.session.SessionLog` the moment it exists (a JSONL journal, flushed at
once, plus an atomically rewritten JSON record), so quitting, Ctrl+C or a
closed terminal lose nothing and `handover study --resume P07` continues at
the next round boundary. What comes next is always read from
`SessionLog.pending`, so a fresh session and a resumed one follow one path.

Tests drive it headless: pass `policy=` (no training), `clock=` (a fake round
clock) and `autotick=False`, then call the round screen's `tick(t)`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.markup import escape
from textual import on, work
from textual.app import App
from textual.binding import Binding
from textual.message import Message
from textual.worker import get_current_worker

from core.errors import InputError, excerpt, printable
from core.study import DEFAULT_SESSIONS_DIR
from core.study.cards import CardGame
from core.study.collector import CollectorHold
from core.study.controllers import make_controller
from core.study.learning import RoundPolicy, first_round_policy, learning_on, round_policies
from core.study.round import RoundEngine
from core.study.session import SessionLog, SessionWriteError, resume_command

from . import terminal_timing
from .lifecycle import PROCESS, SignalExit
from .screens.end import EndScreen
from .screens.final_survey import FinalSurveyScreen
from .screens.onboarding import OnboardingScreen, PracticeScreen
from .screens.ready import ReadyScreen
from .screens.round import RoundResult, RoundScreen
from .screens.start import StartScreen
from .screens.sus import SusScreen
from .screens.tlx import TlxScreen
from .themes import ThemedApp
from .widgets.supervision import WIDGETS_TCSS

BELL_SPACING_S = 0.25
"""Seconds between the bells of one alarm (terminals merge bells rung at once)."""

# Streams of the seeded draws: one per round and purpose, so that a resumed
# round replays the same spawns and deals as the interrupted one would have.
STREAM_ENGINE, STREAM_CARDS = 1, 2
PRACTICE_INDEX = 100


class TrainingStopped(Exception):
    """The app is ending: the training thread stops at its next progress report."""


def step_text(step: tuple) -> str:
    """A SessionLog.pending step in words: "round 2", "the surveys of round 1", ..."""
    if step[0] == "round":
        return f"round {step[1] + 1}"
    if step[0] == "surveys":
        return f"the surveys of round {step[1] + 1}"
    if step[0] == "final_survey":
        return "the final survey"
    return "the end screen"


QUIT_WINDOW_S = 2.0
"""Seconds within which a second Ctrl+Q must follow the first to stop a running session."""



class StudyApp(SignalExit, ThemedApp, App[int]):
    """One participant's session, from the start screen to the end screen.

    Participant mode: no command palette (no theme switching or quitting from
    it in the middle of a round), no quit key in any footer, and once the
    session has begun a stop needs Ctrl+Q (or Ctrl+C) twice within
    `QUIT_WINDOW_S`; the first press only says so.
    """

    CSS_PATH = [WIDGETS_TCSS, "study.tcss"]
    TITLE = "handover study"
    ENABLE_COMMAND_PALETTE = False
    BINDINGS = [
        Binding("ctrl+q", "quit_study", "Quit", show=False, priority=True),
        Binding("ctrl+c", "quit_study", "Quit", show=False, priority=True),
    ]

    SHORT_HEIGHT = 32
    """Below this many rows the boxes of the start, instruction and survey screens lose their margins."""

    def on_resize(self, event) -> None:
        self.set_class(event.size.height < self.SHORT_HEIGHT, "-short")

    @dataclass
    class TrainingProgress(Message):
        """Episodes trained so far (posted from the training thread)."""

        done: int
        total: int

    @dataclass
    class PolicyReady(Message):
        """The policy is trained or loaded."""

        policy: Any

    @dataclass
    class PolicyFailed(Message):
        """Training or loading failed with a one-line error."""

        error: str

    @dataclass
    class RoundPolicyReady(Message):
        """The policies of the rounds up to `index` are rebuilt (learning between rounds)."""

        index: int
        chain: list
        """RoundPolicy of rounds 0..index (`core.study.learning.round_policies`)."""

    @dataclass
    class SessionFailed(Message):
        """The session log could not write (full disk, read-only folder): the one-line error."""

        error: str

    def __init__(
        self,
        *,
        config: Any,
        layout: Any,
        participant: str,
        condition_order: list[str],
        sessions_dir: str | Path = DEFAULT_SESSIONS_DIR,
        pilot: bool = False,
        order_source: str = "counterbalanced",
        policy: Any = None,
        load_policy: Callable[[Callable[[int, int], None]], Any] | None = None,
        log: SessionLog | None = None,
        session_lock: Any = None,
        clock: Callable[[], float] = time.monotonic,
        autotick: bool = True,
        log_options: dict | None = None,
        show_heatmap: bool = True,
        mono: bool = False,
        theme: str | None = None,
        hold_collector: bool | None = None,
    ) -> None:
        # The driver stamps frames and bells as they go out to the terminal (tui.terminal_timing).
        super().__init__(driver_class=terminal_timing.StampingDriver if sys.platform != "win32" else None)
        self.setup_themes(theme)
        self.config = config
        self.maze = layout
        self.participant = participant
        self.condition_order = list(condition_order)
        self.sessions_dir = Path(sessions_dir)
        self.pilot = pilot
        self.order_source = order_source
        self.policy = policy
        self.load_policy = load_policy
        self.session: SessionLog | None = log
        """The session log; created once the policy is ready (its hash goes in the header)."""
        self.session_lock = session_lock
        """The hold on a new session's id taken before the app started (`core.study.lock`); the log takes it over."""
        if log is not None:
            log.on_fault = self._session_fault
            log.hint = resume_command(participant, sessions_dir)
        self.resumed = log is not None
        self._stopping = False
        self.signalled: int | None = None
        """The signal (SIGINT, SIGHUP, SIGTERM) that ended the app, if one did."""
        self.clock = clock
        self.autotick = autotick
        self.log_options = dict(log_options or {})
        self.show_heatmap = show_heatmap
        self.mono = bool(mono) or self.no_color
        """Glyph shades instead of colours (--mono, --no-color or NO_COLOR)."""
        self.exit_message: str | None = None
        """One line the CLI prints after the app ends (where the log is, how to resume)."""
        self.alarms_rung = 0
        """Alarms signalled through `alarm()` (bell + visible alert)."""
        self.bells_rung = 0
        """Terminal bells scheduled by those alarms."""
        self.stage = "start"
        """Where the flow is: start, onboarding, practice, round, tlx, sus, final_survey, end."""
        self.round_results: dict[int, RoundResult] = {}
        self._tlx: dict | None = None
        self._start: StartScreen | None = None
        self._quit_armed_at: float | None = None
        """Clock time of the first Ctrl+Q of a pair, or None."""
        self.round_policies: dict[int, Any] = {}
        """Round index -> the RoundPolicy it runs (`core.study.learning`), once known."""
        hold = autotick if hold_collector is None else hold_collector
        self.collector: CollectorHold | None = CollectorHold() if hold else None
        """Python's garbage collector: frozen after set-up, held off during the timed rounds (by default when
        the rounds run on their own clock, `autotick`)."""

    # ---- start and policy ---------------------------------------------

    def on_mount(self) -> None:
        self.hook_signals()
        resume_text = None
        if self.session is not None:
            resume_text = step_text(self.session.pending)

        details = [
            f"[b]Rounds[/b]  {self.config.study.round_s:g} s each; robot acts {self.config.study.action_rate_hz:g}/s; "
            f"metric {self.config.study.metric}, flagged fraction {self.config.handover.fraction:g}",
            f"[b]Layout[/b]  {escape(printable(self.maze.name))}; seed {self.config.study.seed}",
        ]
        if self.config.study.learn_between_rounds:
            details.append(f"[b]Learning[/b]  between rounds ({self.config.study.learn_between_rounds}): round 2 runs "
                           "the "
                           "policy updated from round 1's human actions")
        self._start = StartScreen(
            self.participant,
            self.condition_order,
            pilot=self.pilot,
            order_source=self.order_source,
            details=details,
            resume_text=resume_text,
        )
        self.push_screen(self._start, self._after_start)
        if self.policy is not None:
            self._policy_ready(self.policy)
        elif self.load_policy is not None:
            self._start.set_status("Preparing the robot's policy ...", ready=False)
            self._train()
        else:
            raise RuntimeError("StudyApp needs policy= or load_policy=")

    @work(thread=True, exclusive=True, group="policy")
    def _train(self) -> None:
        last = [-1]
        worker = get_current_worker()

        def progress(done: int, total: int) -> None:
            # Training must stop with the app (a closed terminal, SIGTERM, Ctrl+Q):
            # raising here ends the training loop at its next chunk of episodes.
            if self._stopping or worker.is_cancelled or PROCESS.interrupted():
                raise TrainingStopped
            percent = int(100 * done / max(total, 1))
            if percent != last[0]:
                last[0] = percent
                self.post_message(self.TrainingProgress(done, total))

        load = self.load_policy
        if load is None:
            return
        try:
            policy = load(progress)
        except TrainingStopped:
            return
        except InputError as exc:
            self.post_message(self.PolicyFailed(str(exc)))
            return
        self.post_message(self.PolicyReady(policy))

    @on(TrainingProgress)
    def _progress(self, message: TrainingProgress) -> None:
        if self._start is not None:
            self._start.set_status(
                f"Training the robot's policy: {message.done:,} of {message.total:,} episodes", ready=False
            )

    @on(PolicyReady)
    def _ready_message(self, message: PolicyReady) -> None:
        self._policy_ready(message.policy)

    @on(PolicyFailed)
    def _failed(self, message: PolicyFailed) -> None:
        self._fail(message.error)

    @on(SessionFailed)
    def _session_failed(self, message: SessionFailed) -> None:
        self._fail(message.error)

    def _session_fault(self, error: SessionWriteError) -> None:
        # Called by the session log from whichever thread met the fault; a message is thread-safe.
        self.post_message(self.SessionFailed(str(error)))

    def _policy_ready(self, policy: Any) -> None:
        self.policy = policy
        try:
            if self.session is None:
                options = {"lock": self.session_lock, "on_fault": self._session_fault,
                           "hint": resume_command(self.participant, self.sessions_dir), **self.log_options}
                self.session = SessionLog.create(
                    self.sessions_dir,
                    self.participant,
                    self.config,
                    self.maze,
                    policy.info(),
                    self.condition_order,
                    pilot=self.pilot,
                    **options,
                )
            else:
                logged = (self.session.data.get("policy") or {}).get("sha256")
                if logged and logged != policy.sha256:
                    raise InputError(
                        self.session.journal_path,
                        "the policy trained now differs from the one this session started with "
                        f"({policy.sha256[:12]} vs {logged[:12]}); same config, seed and version needed",
                    )
        except InputError as exc:
            self._fail(str(exc))
            return
        if self.collector is not None and not self.collector.frozen:
            self.collector.freeze_setup()  # the policy and the app are set up: never walk them again
        if self._start is not None:
            log = escape(printable(self.session.json_path))
            self._start.set_status(f"Policy ready (accuracy {policy.accuracy:.1%}). Log: {log}", ready=True)

    def _fail(self, error: str) -> None:
        if self.return_code == 2 and self.exit_message:
            return  # the first fault is the one to report
        self.exit_message = f"handover: error: {printable(error)}"
        if self.session is not None:
            self._close_session()
        self.exit(2, return_code=2)

    def _close_session(self) -> None:
        """Close the session's log; first stop a round on the screen, whose next due step would journal to it."""
        if self.session is None:
            return
        for screen in self.screen_stack:
            if isinstance(screen, RoundScreen):
                screen.halt()
        self.session.close()

    def stop_work(self) -> None:
        """End the training thread at its next progress report (the app is ending)."""
        self._stopping = True
        try:
            self.workers.cancel_all()
        except Exception:
            pass

    def release_lock(self) -> None:
        """Let go of the session's id if no session log took the lock over (idempotent)."""
        if self.session_lock is not None:
            self.session_lock.release()

    # ---- the flow -----------------------------------------------------

    @property
    def session_log(self) -> SessionLog:
        """The session log, once it exists (the flow past the start screen runs only then)."""
        if self.session is None:
            raise RuntimeError("the session log is not open yet")
        return self.session

    def _after_start(self, _: bool | None = None) -> None:
        self._start = None
        # Onboarding until the first round is played (also when resuming before it).
        if self.session_log.pending == ("round", 0):
            self.stage = "onboarding"
            self.session_log.note("onboarding_start")
            self.push_screen(OnboardingScreen(self.config, self.condition_order), self._after_onboarding)
        else:
            self._next()

    def _after_onboarding(self, _: bool | None = None) -> None:
        self.stage = "practice"
        self.session_log.note("practice_start")
        condition = self.config.study.practice_controller
        self._practice_engines = 0
        cards = CardGame(self.config.study.card_pairs, self._rng(STREAM_CARDS, PRACTICE_INDEX),
                         self.config.study.card_flip_back_s)
        self.push_screen(
            PracticeScreen(
                self._practice_engine,
                condition,
                cards=cards,
                policy=self.policy,
                title="Practice",
                **self._screen_options(),
            ),
            self._after_practice,
        )

    def _practice_engine(self, condition: str) -> RoundEngine:
        self._practice_engines += 1
        return self._engine(condition, PRACTICE_INDEX + self._practice_engines, practice=True, on_event=None)

    def _after_practice(self, result: RoundResult | None) -> None:
        if result is not None:
            self.session_log.note(
                "practice_end",
                duration_s=round(result.duration_s, 3),
                matches=result.matches,
                human_actions=int(result.stats.human_actions),
            )
        self._next()

    def _next(self) -> None:
        step = self.session_log.pending
        if step[0] == "round":
            self._play_round(step[1])
        elif step[0] == "surveys":
            self._surveys(step[1])
        elif step[0] == "final_survey":
            self.stage = "final_survey"
            self.push_screen(FinalSurveyScreen(self.condition_order), self._after_final)
        else:
            self._finish()

    def _play_round(self, index: int) -> None:
        if self._round_policy(index) is None:
            self._prepare_round_policy(index)
            return
        # The clock starts only when the participant says so, not while they read.
        self.stage = "ready"
        condition = self.condition_order[index]
        screen = ReadyScreen(index, len(self.condition_order), condition, self.config.study.round_s)
        self.push_screen(screen, lambda go: self._start_round(index) if go else None)

    def _start_round(self, index: int) -> None:
        self.stage = "round"
        condition = self.condition_order[index]
        run = self._round_policy(index)
        engine = self._engine(condition, index, practice=False, on_event=self.session_log.event, policy=run.policy)
        study = self.config.study
        cards = CardGame(study.card_pairs, self._rng(STREAM_CARDS, index), study.card_flip_back_s,
                         on_event=self.session_log.event)
        self.session_log.start_round(index, condition, engine.controller, fields=run.log_fields())
        title = f"Round {index + 1} of {len(self.condition_order)}"
        screen = RoundScreen(engine, cards, run.policy, title=title, condition=condition, collector=self.collector,
                             **self._screen_options())
        self.push_screen(screen, lambda result: self._after_round(index, result))

    def _after_round(self, index: int, result: RoundResult | None) -> None:
        if result is None:
            return
        self.round_results[index] = result
        self.session_log.end_round(result.stats, result.matches, duration_s=result.duration_s)
        if self.collector is not None:
            # Between the rounds: the collector runs again (its pause is timed, and journaled).
            self.session_log.note("collector", index=index, **self.collector.end().to_dict())
        self._next()

    def _surveys(self, index: int) -> None:
        self.stage = "tlx"
        self.push_screen(TlxScreen(index + 1), lambda tlx: self._after_tlx(index, tlx))

    def _after_tlx(self, index: int, tlx: dict | None) -> None:
        if tlx is None:
            return
        self._tlx = tlx
        # Journalled at once; the record gets it together with the SUS answers.
        self.session_log.note("tlx_answered", index=index, tlx=tlx)
        self.stage = "sus"
        self.push_screen(SusScreen(index + 1), lambda sus: self._after_sus(index, sus))

    def _after_sus(self, index: int, sus: dict | None) -> None:
        if sus is None or self._tlx is None:
            return
        self.session_log.record_surveys(index, self._tlx, sus["items"])
        self._tlx = None
        self._next()

    def _after_final(self, answers: dict | None) -> None:
        if answers is None:
            return
        self.session_log.record_final_survey(answers)
        self._next()

    def _finish(self) -> None:
        self.stage = "end"
        path = self.session_log.close()
        self.exit_message = f"session {self.participant} complete: {path}"
        self.push_screen(EndScreen(self.session_log.data["rounds"], str(path), pilot=self.pilot))

    # ---- learning between rounds -----------------------------------------

    def _round_policy(self, index: int) -> Any:
        """The RoundPolicy of round `index`, or None while it is still to be learned."""
        if index not in self.round_policies:
            if index == 0:
                self.round_policies[0] = first_round_policy(self.policy, self.config)
            elif not learning_on(self.config):
                self.round_policies[index] = RoundPolicy(index, self.policy)
        return self.round_policies.get(index)

    def _prepare_round_policy(self, index: int) -> None:
        """Learn the policy of round `index` from the logged rounds before it, in a worker."""
        self.stage = "learning"
        # Neutral words: whether participants are told that the robot learns is the study's choice.
        self.notify("Preparing the next round ...", title="One moment", timeout=3)
        rounds = [dict(r) for r in self.session_log.data["rounds"] if r["index"] < index]
        self._learn_rounds(index, rounds, str(self.session_log.journal_path))

    @work(thread=True, exclusive=True, group="learn")
    def _learn_rounds(self, index: int, rounds: list[dict], source: str) -> None:
        try:
            chain = round_policies(self.policy, self.config, rounds, index, source)
        except InputError as exc:
            self.post_message(self.PolicyFailed(str(exc)))
            return
        except Exception as exc:  # a bug must not take the session down with it: it stays resumable
            text = excerpt(f"{type(exc).__name__}: {exc}", 200)
            self.post_message(self.PolicyFailed(
                f"{source}: internal error while learning between rounds ({text}); every round so far is kept. "
                f"Resume with: {resume_command(self.participant, self.sessions_dir)}"))
            return
        self.post_message(self.RoundPolicyReady(index, chain))

    @on(RoundPolicyReady)
    def _round_policy_ready(self, message: RoundPolicyReady) -> None:
        for run in message.chain:
            self.round_policies[run.index] = run
        if self.stage == "learning" and self.session is not None and self.session.pending == ("round", message.index):
            self._play_round(message.index)

    # ---- pieces -------------------------------------------------------

    def _rng(self, stream: int, index: int) -> np.random.Generator:
        return np.random.default_rng([int(self.config.study.seed), stream, index])

    def _engine(self, condition: str, index: int, *, practice: bool, on_event, policy: Any = None) -> RoundEngine:
        policy = policy or self.policy
        controller = make_controller(condition, policy=policy, **self.config.controller_params(condition))
        return RoundEngine(
            policy.world(),
            policy.env,
            policy.actions,
            controller,
            self.config.round_config(practice=practice),
            self._rng(STREAM_ENGINE, index),
            on_event=on_event,
            optimal=policy.optimal,
        )

    def _screen_options(self) -> dict:
        return {
            "clock": self.clock,
            "autotick": self.autotick,
            "metric": self.config.study.metric,
            "fraction": self.config.handover.fraction,
            "show_heatmap": self.show_heatmap,
            "mono": self.mono,
        }

    def alarm(self, beeps: int, on_bell: Callable[[float], None] | None = None, with_next_frame: bool = False) -> None:
        """The robot asks for help: `beeps` terminal bells and a visible alert.

        The first bell is written at once, ahead of the frame showing the
        alarm, or (`with_next_frame`: the screen that shows it has not been
        drawn yet) right after that frame; `on_bell` gets the moment its write
        to the terminal began (`tui.terminal_timing`; never called headless).
        """
        self.alarms_rung += 1
        self.bells_rung += int(beeps)
        for i in range(int(beeps)):
            if i == 0:
                terminal_timing.ring_bell(self, on_bell, with_next_frame=with_next_frame)
            else:
                self.set_timer(i * BELL_SPACING_S, lambda: terminal_timing.ring_bell(self))
        self.notify("The robot needs your help: give it one action (← → ↑).", title="ALARM", severity="warning",
                    timeout=2)

    # ---- leaving --------------------------------------------------------

    def action_quit_study(self) -> None:
        """Quit; once the session has begun, only on a second press within QUIT_WINDOW_S."""
        if self.stage not in ("start", "end") and self.session is not None:
            now = self.clock()
            armed = self._quit_armed_at
            if armed is None or not 0 <= now - armed <= QUIT_WINDOW_S:
                self._quit_armed_at = now
                self.notify(f"Press Ctrl+Q again within {QUIT_WINDOW_S:g} s to stop the session "
                            "(it can be resumed).", title="Stop the session?", severity="warning",
                            timeout=QUIT_WINDOW_S)
                return
        self._quit_now()

    def _quit_now(self) -> None:
        """Quit; an unfinished session keeps its journal and can be resumed."""
        if self.stage == "end" or self.session is None:
            self.exit(0, return_code=0)
            return
        if self.stage == "start" and self.session.discard_unstarted():
            # Left at the start screen of a new session: nothing began, so nothing is kept.
            self.exit_message = f"session {self.participant} not started; nothing was recorded"
            self.exit(0, return_code=0)
            return
        step = self.session.pending
        mid_round = self.session.round_in_progress is not None
        path = self.session.journal_path
        self._close_session()
        if mid_round:
            where = f"during round {step[1] + 1}"
        elif self.stage in ("onboarding", "practice"):
            where = f"during the {self.stage} (before round 1)"
        else:
            where = f"before {step_text(step)}"
        self.exit_message = (
            f"session {self.participant} stopped {where}; every event so far is in {path}. "
            f"Resume with: {resume_command(self.participant, self.sessions_dir)}"
        )
        self.exit(1, return_code=1)

    def on_process_signal(self, signum: int) -> None:
        # A closed terminal or SIGTERM: close the journal (a round in progress is marked for replay) and leave.
        self.signalled = signum
        self.stop_work()
        if self.session is not None and self.stage == "start":
            self.session.discard_unstarted()
        elif self.session is not None and self.stage != "end":
            self._close_session()
        self.exit(130, return_code=130)

    def on_unmount(self) -> None:
        # The app can also end through an exception or a signal: never leave the journal open.
        self.unhook_signals()
        self._stopping = True
        if self.collector is not None:
            self.collector.release()
        if self.session is not None and self.stage != "end":
            self._close_session()
