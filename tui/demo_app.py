"""`handover demo`: a trained robot running with its confidence maps and the card game.

The app trains (or loads from the cache) in a worker thread with a progress
bar, then shows `SupervisionView`. It owns the round clock: an interval timer
at the action rate moves it forward unless paused; `n` steps one robot tick.
Tests pass ``autoplay=False`` and drive the clock themselves (`step`,
`advance`), so nothing depends on wall-clock time.

`u` teaches the robot live (docs/method.md, "Learning from handovers"): the
human actions given since the last update (answers to alarms, steps driven
while holding control) update the policy in a worker thread
(`core.sim.learn.update_policy`), and the robot's actions, the trigger's
flagged states and the maps switch to the updated policy in place, the robot
where it stands.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from textual import on, work
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Container, Vertical
from textual.timer import Timer
from textual.widgets import Footer, Header, Label, ProgressBar
from textual.worker import get_current_worker

from core.errors import InputError, printable
from core.sim.budget import DEFAULTS
from core.sim.config import ResolvedSettings
from core.sim.deploy import deployed_policy
from core.sim.learn import update_policy
from core.sim.metrics import METRICS
from core.sim.policyfile import cached_policy
from core.sim.trigger import DEFAULT_FRACTION
from core.study.cards import CardGame
from core.study.controllers import CONTROLLERS, make_controller
from core.study.labels import records_from_events
from core.study.learning import learn_seed
from core.study.round import RoundConfig, RoundEngine

from .lifecycle import PROCESS, SignalExit
from .safe import markup
from .themes import ThemedApp
from .widgets.footer import SteadyFooter
from .widgets.supervision import SupervisionView

FRACTION_STEP = 0.05
FRACTION_MIN, FRACTION_MAX = 0.05, 0.95
BELL_SPACING_S = 0.25


FLAGGED_KEYS = Binding.Group("flagged", compact=True)


class _Stopped(Exception):
    """The app is ending: the training thread stops at its next progress report."""


class DemoApp(SignalExit, ThemedApp, App[int]):
    """The robot, its confidence maps and the card board, live."""

    CSS_PATH = ["widgets/widgets.tcss", "app.tcss"]
    TITLE = "handover demo"
    BINDINGS = [
        Binding("p", "pause", "pause"),
        Binding("n,full_stop", "step", "step", key_display="n"),
        Binding("m", "cycle_metric", "metric"),
        Binding("plus,equals_sign", "fraction(1)", "+flagged", key_display="+", group=FLAGGED_KEYS),
        Binding("minus", "fraction(-1)", "-flagged", key_display="-", group=FLAGGED_KEYS),
        Binding("u", "learn", "learn"),
        Binding("q", "quit", "quit"),
        # Reached only where the view's own Space (take/return control) is off: the controller hands over by itself.
        Binding("space", "space_hint", show=False),
    ]

    def __init__(
        self,
        layout: Any,
        *,
        seed: int = 0,
        controller: str = "robot",
        metric: str = "hucb",
        fraction: float = DEFAULT_FRACTION,
        rate_hz: float = 2.0,
        policy: Any = None,
        settings: ResolvedSettings | None = None,
        cache_dir: Any = None,
        autoplay: bool = True,
        mono: bool = False,
        card_pairs: int = 8,
        alarm_beeps: int = 3,
        theme: str | None = None,
        learn_method: str = "margin",
        deploy: Any = None,
    ) -> None:
        super().__init__()
        self.setup_themes(theme)
        self.maze = layout
        self.seed = int(seed)
        self.controller_name = controller
        self.metric = metric
        self.fraction = float(fraction)
        self.rate_hz = float(rate_hz)
        self.deploy = deploy
        """The layout the trained robot runs on (`core.sim.deploy`), or None: the one it was trained on."""
        self.policy = policy
        self.settings = settings or DEFAULTS
        """The settings (budget in numbers: the demo command resolves `auto` for the layout)."""
        self.cache_dir = cache_dir
        self.autoplay = autoplay
        self.mono = bool(mono) or self.no_color
        self.card_pairs = card_pairs
        self.alarm_beeps = alarm_beeps
        self.alarms_rung = 0
        """Alarms shown so far (every call of `alarm`)."""
        self.bells_rung = 0
        """Bells rung so far (headless `bell()` is silent, so tests count here)."""
        self.paused = not autoplay
        self.engine: RoundEngine | None = None
        self.view: SupervisionView | None = None
        self._t = 0.0
        self._last = time.monotonic()
        self._timer: Timer | None = None
        self.learn_method = learn_method
        """Learning method of the `u` key (`core.sim.learn.METHODS`)."""
        self.learning = False
        """An update is running in its worker."""
        self.updates: list[Any] = []
        """LearnReport of every update so far."""
        self.last_update = ""
        """What the last update changed, in words (also shown as a notice)."""
        self._labels_from = 0
        """Index into the engine's events of the first human action not learned from yet."""
        self._stopping = False
        self.sub_title = f"{printable(layout.name)} · seed {seed} · controller {printable(controller)}"
        if deploy is not None:
            self.sub_title += f" · deployed on {printable(deploy.name)}"

    # -- composition ----------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Header()
        with Container(id="main"):
            if self.policy is None:
                with Vertical(id="loading"):
                    yield Label(f"Training the policy for {printable(self.maze.name)} (seed {self.seed})…",
                                id="loading-title", markup=False)
                    yield Label("cached after the first run", classes="hint")
                    yield ProgressBar(total=self.settings.train.episodes, show_eta=False, id="progress")
        yield SteadyFooter(compact=True, show_command_palette=False)

    def on_mount(self) -> None:
        self.hook_signals()
        if self.policy is None:
            self.train()
        else:
            self.call_after_refresh(self._policy_ready, self.policy)

    @work(thread=True, exclusive=True)
    def train(self) -> None:
        worker = get_current_worker()

        def progress(done: int, total: int) -> None:
            # Training stops with the app (q, a closed terminal, SIGTERM): no orphan at full CPU.
            if worker.is_cancelled or self._stopping or PROCESS.interrupted():
                raise _Stopped
            self.call_from_thread(self._progress, done, total)

        try:
            policy = cached_policy(self.maze, self.seed, self.settings, progress=progress, cache=self.cache_dir)
            if self.deploy is not None:
                policy = deployed_policy(policy, self.deploy)
        except _Stopped:
            return
        except InputError as exc:
            # A setting the command line could not check up front (e.g. tables too big): one line, exit 2.
            self.call_from_thread(self._fail, str(exc))
            return
        self.call_from_thread(self.call_later, self._policy_ready, policy)  # built on the app's own loop

    def on_unmount(self) -> None:
        self.stop_work()
        self.unhook_signals()

    def stop_work(self) -> None:
        """A training thread still running stops at its next progress report (the app is ending)."""
        self._stopping = True

    def on_process_signal(self, signum: int) -> None:
        self.stop_work()
        self.exit_message = "handover: interrupted"
        self.exit(130, return_code=130)

    def _fail(self, error: str) -> None:
        self.exit_message = f"handover: error: {error}"
        self.exit(2, return_code=2)

    def _progress(self, done: int, total: int) -> None:
        for bar in self.query("#progress").results(ProgressBar):
            bar.update(total=total, progress=done)

    async def _policy_ready(self, policy: Any) -> None:
        """The policy is there: build the round and show it."""
        self.policy = policy
        engine_rng, card_rng = np.random.default_rng(self.seed).spawn(2)
        controller = make_controller(
            self.controller_name, policy=policy, metric=self.metric, fraction=self.fraction
        )
        config = RoundConfig(duration_s=0.0, action_rate_hz=self.rate_hz, alarm_beeps=self.alarm_beeps)
        self.engine = RoundEngine(
            policy.world(), policy.env, policy.actions, controller, config, engine_rng, optimal=policy.optimal
        )
        self.engine.start(0.0)
        cards = CardGame(self.card_pairs, card_rng)
        self.view = SupervisionView(
            self.engine, policy, cards, self.clock, metric=self.metric, fraction=self.fraction, mono=self.mono,
            id="supervision",
        )
        # The view takes the loading panel's place as a child of the screen itself: one container less
        # for Textual to redraw on every robot step.
        await self.query_one("#main").remove()
        await self.screen.mount(self.view, before=self.query_one(Footer))
        self._update_note()
        self.view.focus()
        self._last = time.monotonic()
        self._timer = self.set_interval(1.0 / self.rate_hz, self._tick, pause=not self.autoplay)

    # -- the clock -------------------------------------------------------------
    def clock(self) -> float:
        """Round time now: the virtual clock, running only while not paused."""
        if self.paused:
            return self._t
        return self._t + (time.monotonic() - self._last)

    def _tick(self) -> None:
        if self.paused or self.view is None:
            return
        now = time.monotonic()
        if self.view.too_small:
            # Hidden behind "terminal too small": the robot waits rather than run (and alarm) unseen.
            self._last = now
            return
        self._t += now - self._last
        self._last = now
        self.view.advance(self._t)

    def stop_clock(self) -> None:
        """Stop the interval timer for good (tests, benchmarks)."""
        self.paused = True
        if self._timer is not None:
            self._timer.stop()

    def step(self) -> list[dict]:
        """One robot tick now (the `n` key)."""
        if self.view is None or self.engine is None:
            return []
        out = self.view.step()
        self._t = max(self._t, self.engine.t)
        self._last = time.monotonic()
        return out

    def advance(self, t: float) -> list[dict]:
        """Move the round clock to t (tests)."""
        if self.view is None:
            return []
        self._t = max(self._t, float(t))
        return self.view.advance(self._t)

    def action_space_hint(self) -> None:
        """Space under a controller that does not take it: say so, and how to get a demo where it does."""
        description = getattr(CONTROLLERS.get(self.controller_name), "description", "")
        self.notify(f"Space does nothing with --controller {self.controller_name} ({description}); "
                    "`handover demo --controller human` hands control over on Space.", title="Space", timeout=5)

    # -- the alarm ------------------------------------------------------------
    def alarm(self, beeps: int) -> None:
        """The one place that rings the bell (`beeps` times, spaced) and shows the alert."""
        self.alarms_rung += 1
        for i in range(max(0, int(beeps))):
            if i == 0:
                self._ring()
            else:
                self.set_timer(i * BELL_SPACING_S, self._ring)
        self.notify("The robot is unsure here: give it one action (←/l, →/r, ↑/f).", title="Robot asks for help",
                    severity="warning", timeout=2.5)

    def _ring(self) -> None:
        self.bells_rung += 1
        self.bell()

    @on(SupervisionView.AlarmRaised)
    def _on_alarm(self, message: SupervisionView.AlarmRaised) -> None:
        self.alarm(message.beeps)

    # -- actions ----------------------------------------------------------------
    HIDDEN_WHILE_TOO_SMALL = ("step", "cycle_metric", "fraction", "learn")
    """Actions that change what the panels show: off while "terminal too small" hides them."""

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in self.HIDDEN_WHILE_TOO_SMALL:
            if self.view is None or self.view.too_small:
                return False
            if action == "learn" and self.learning:
                return None  # shown, disabled, until the update is in
        return True

    @on(SupervisionView.SizeChecked)
    def _size_checked(self) -> None:
        if self.screen_stack:  # the message can arrive while the app is closing
            self.refresh_bindings()

    def _update_note(self) -> None:
        if self.view is None:
            return
        self.view.paused = self.paused
        note = f"{self.controller_name} · {self.metric} {self.fraction:.0%}"
        if self.learning:
            note += " · learning…"
        elif self.updates:
            n = sum(r.labels for r in self.updates)
            note += f" · learned from {n} action{'s' if n != 1 else ''}"
        self.view.note = note
        self.view.sync()

    def action_pause(self) -> None:
        if self.view is None:
            return
        if self.paused:
            self._last = time.monotonic()
            self.paused = False
            if self._timer is not None:
                self._timer.resume()
        else:
            self._t = self.clock()
            self.paused = True
        self._update_note()

    def action_step(self) -> None:
        self.step()

    def action_cycle_metric(self) -> None:
        if self.view is None:
            return
        names = list(METRICS)
        self.metric = names[(names.index(self.metric) + 1) % len(names)] if self.metric in names else names[0]
        self.view.set_metric(self.metric)
        self._update_note()

    def action_fraction(self, direction: int) -> None:
        if self.view is None:
            return
        new = round(min(FRACTION_MAX, max(FRACTION_MIN, self.fraction + direction * FRACTION_STEP)), 2)
        if new == self.fraction:
            self.bell()
            return
        self.fraction = new
        self.view.set_fraction(new)
        self._update_note()

    # -- teaching the robot ------------------------------------------------------
    def pending_labels(self) -> list:
        """The human actions given since the last update, as handover records."""
        if self.engine is None:
            return []
        return records_from_events(self.engine.events[self._labels_from:], self.policy.world(), "demo")

    def action_learn(self) -> None:
        """Learn from the human actions given since the last update (a worker thread; the robot runs on)."""
        if self.view is None or self.engine is None or self.learning:
            return
        records = self.pending_labels()
        if not records:
            self.notify("Nothing new to learn from: answer an alarm or drive the robot first.",
                        title="Teach the robot", severity="warning", timeout=3)
            return

        self._labels_from = len(self.engine.events)
        self.learning = True
        self.refresh_bindings()
        self._update_note()
        self.notify(f"Learning from {len(records)} of your action{'s' if len(records) != 1 else ''} ...",
                    title="Teach the robot", timeout=2)
        self.learn(self.policy, records, learn_seed(self.seed, len(self.updates)))

    @work(thread=True, exclusive=True, group="learn")
    def learn(self, policy: Any, records: list, seed: int) -> None:
        try:
            new, report = update_policy(policy, records, self.learn_method, seed=seed)
        except InputError as exc:
            self.call_from_thread(self._learn_failed, str(exc))
            return
        self.call_from_thread(self._learned, policy, new, report, records)

    def _learn_failed(self, error: str) -> None:
        self.learning = False
        self.refresh_bindings()
        self._update_note()

        self.notify(markup(error), title="Learning failed", severity="error", timeout=6)

    def _learned(self, old: Any, new: Any, report: Any, records: list) -> None:
        """Swap the updated policy in: robot actions, flagged states and maps; the robot stays where it is."""
        self.policy = new
        if self.engine is None or self.view is None:
            return  # the app is ending
        self.engine.swap_actions(new.actions, new.optimal)
        self.view.set_policy(new)
        self.updates.append(report)
        self.learning = False
        self.last_update = update_summary(old, new, report, records, self.metric, self.fraction)
        self.refresh_bindings()
        self._update_note()
        self.notify(self.last_update, title="The robot learned", timeout=8)


def update_summary(old: Any, new: Any, report: Any, records: list, metric: str, fraction: float) -> str:
    """What one update changed, in a few lines: labels, greedy actions, accuracy, flagged states."""
    alarms = sum(r.source == "alarm" for r in records)
    n_ev = int(old.evaluable.sum())
    before = old.unconfident(metric, fraction)
    after = new.unconfident(metric, fraction)
    return (
        f"{report.labels} action{'s' if report.labels != 1 else ''} at {report.labelled_states} "
        f"state{'s' if report.labelled_states != 1 else ''} ({alarms} answering alarms, "
        f"{report.labels - alarms} driving); {report.method}.\n"
        f"Greedy action changed in {len(report.changed_states)} of {n_ev} states "
        f"({report.changed_at_labels} of the labelled).\n"
        f"Accuracy {100 * old.accuracy:.1f}% -> {100 * new.accuracy:.1f}%.\n"
        f"Flagged ({metric} {fraction:.0%}): {int(before.sum())} -> {int(after.sum())} states, "
        f"{int((before & ~old.accurate).sum())} -> {int((after & ~new.accurate).sum())} of them wrong."
    )
