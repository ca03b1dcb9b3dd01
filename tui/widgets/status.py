"""One-line status bar: round clock, targets, matches, handovers, alarms."""

from __future__ import annotations

from dataclasses import dataclass

from rich.cells import cell_len
from rich.segment import Segment
from rich.style import Style
from textual.reactive import reactive
from textual.strip import Strip
from textual.widget import Widget

from .line_styles import LineStyles


def first_line(text: str, width: int) -> str:
    """What fits of `text` on one line of `width` cells, broken between words as wrapping text does."""
    if cell_len(text) <= width:
        return text
    cut = text.rfind(" ", 0, width + 1)
    if cut <= 0:
        return text  # one long word: cropped to the width when drawn
    return text[:cut].rstrip()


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


PAD = 1
"""Blank cells on each side of the text. Drawn here rather than as CSS padding, so the bar
takes the direct path of `LineStyles.render_lines`."""


class StatusBar(LineStyles, Widget):
    """Shows a StatusInfo; repaints only when the shown text changes.

    Drawn with the line API: the clock changes the text every second or so,
    and one cached strip is far cheaper to redraw than a rendered Content.
    """

    info: reactive[StatusInfo] = reactive(StatusInfo, repaint=False)

    def __init__(self, *, name: str | None = None, id: str | None = None, classes: str | None = None) -> None:
        super().__init__(name=name, id=id, classes=classes)
        self._strip: tuple[str, int, Strip] | None = None

    def watch_info(self, old: StatusInfo, new: StatusInfo) -> None:
        if old.text() != new.text():
            self.refresh()

    def forget_drawing(self) -> None:
        self._strip = None

    def render_line(self, y: int) -> Strip:
        width = self.line_width()
        text = self.info.text() if y == 0 else ""
        cached = self._strip
        if y == 0 and cached is not None and cached[:2] == (text, width):
            return cached[2]
        base = self._base_style()
        inner = max(0, width - 2 * PAD)
        shown = first_line(text, inner)
        fill = Style(bgcolor=base.bgcolor)  # blank cells carry the background only, as rendered text pads
        body = Strip([Segment(shown, base)] if shown else []).crop(0, inner).adjust_cell_length(inner, fill)
        pad = [Segment(" " * PAD, fill)] if width >= 2 * PAD else []
        strip = Strip([*pad, *body, *pad]).adjust_cell_length(width, fill)
        if y == 0:
            self._strip = (text, width, strip)
        return strip
