"""One-line status bar: round clock, targets, matches, handovers, alarms."""

from __future__ import annotations

from dataclasses import dataclass

from textual.content import Content
from textual.reactive import reactive
from textual.widget import Widget


def clock_text(seconds: float) -> str:
    s = max(0, int(seconds))
    return f"{s // 60}:{s % 60:02d}"


@dataclass(frozen=True)
class StatusInfo:
    """What the status bar shows (an immutable value, so a reactive can hold it)."""

    elapsed_s: float = 0.0
    """Round time so far."""
    remaining_s: float | None = None
    """Time left, None for an untimed round."""
    targets: int = 0
    """Targets found."""
    matches: int = 0
    """Card pairs matched."""
    handovers: int = 0
    """Hand-overs to the human."""
    alarms: int = 0
    """Alarms raised."""
    paused: bool = False
    """The robot clock is stopped."""
    note: str = ""
    """Extra text (controller, metric, ...)."""

    def text(self) -> str:
        clock = clock_text(self.elapsed_s)
        if self.remaining_s is not None:
            clock = f"{clock} (left {clock_text(self.remaining_s)})"
        parts = [
            f"time {clock}",
            f"targets {self.targets}",
            f"matches {self.matches}",
            f"handovers {self.handovers}",
            f"alarms {self.alarms}",
        ]
        if self.paused:
            parts.append("PAUSED")
        if self.note:
            parts.append(self.note)
        return " │ ".join(parts)


class StatusBar(Widget):
    """Shows a StatusInfo; repaints only when the shown text changes."""

    info: reactive[StatusInfo] = reactive(StatusInfo, repaint=False)

    def watch_info(self, old: StatusInfo, new: StatusInfo) -> None:
        if old.text() != new.text():
            self.refresh()

    def render(self) -> Content:
        return Content(self.info.text())
