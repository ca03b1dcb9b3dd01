"""The maze: obstacles, the ball, the trap, the robot with its heading arrow.

Two header lines say who is in control and carry the alarm banner. Drawn with
the line API; a robot move repaints only the two cells involved.
"""

from __future__ import annotations

from typing import Any

from rich.cells import cell_len
from rich.segment import Segment
from rich.style import Style
from textual.geometry import Region, Size
from textual.reactive import reactive
from textual.strip import Strip
from textual.widget import Widget

from .glyphs import ARROWS, BALL, TRAP, c256, style

HEADER_LINES = 2
"""Control line and alarm banner, above the maze border."""

HEADER_MIN_WIDTH = 18
"""Columns the header needs ("control:  HUMAN", " ⚠ HELP: act once "), however narrow the maze."""

ALARM_BANNERS = (
    " ⚠ HELP: robot unsure, act once ",
    " ⚠ HELP: unsure, act once ",
    " ⚠ HELP: act once ",
    " ⚠ HELP ",
)
"""The alarm banner, longest first: the widest that fits the panel is shown
(a narrow maze, or two-column cells at 120x40, must not cut off "act once")."""


class GridView(Widget):
    """The robot's world, as the supervisor sees it."""

    DEFAULT_CSS = """
    GridView { height: auto; }
    """

    pose: reactive[tuple[int, int, int] | None] = reactive(None, repaint=False)
    """(row, col, heading) of the robot, or None before the round starts."""
    in_control: reactive[str] = reactive("robot", repaint=False)
    """"robot" or "human"."""
    alarm: reactive[bool] = reactive(False, repaint=False)
    """The robot asks for help: banner shown, robot drawn red."""
    stuck: reactive[bool] = reactive(False, repaint=False)
    """The robot sits in the trap (penalty time)."""
    mono: reactive[bool] = reactive(False)
    """No-colour terminal: rely on glyphs and reverse video."""

    def __init__(
        self,
        layout: Any,
        env: Any,
        mono: bool = False,
        *,
        name: str | None = None,
        id: str | None = None,
        classes: str | None = None,
    ) -> None:
        super().__init__(name=name, id=id, classes=classes)
        self.maze = layout
        self.goal = env.goal
        self.trap = env.trap
        self.set_reactive(GridView.mono, bool(mono))
        self.set_reactive(GridView.preferred_cell_width, 3 if layout.cols <= 14 else 2)
        self._lines: dict[int, Strip] = {}

    # -- geometry ---------------------------------------------------------
    preferred_cell_width: reactive[int] = reactive(3, layout=True)
    """Columns a maze cell takes (3 or 2); the screen narrows it on small terminals."""

    def watch_preferred_cell_width(self) -> None:
        self._lines.clear()

    def cell_width(self, width: int | None = None) -> int:
        """The preferred cell width, narrower if the widget is squeezed."""
        width = self.size.width if width is None else width
        for w in range(self.preferred_cell_width, 1, -1):
            if self.maze.cols * w + 2 <= width:
                return w
        return 1

    def get_content_width(self, container: Size, viewport: Size) -> int:
        return max(self.maze.cols * self.preferred_cell_width + 2, HEADER_MIN_WIDTH)

    def get_content_height(self, container: Size, viewport: Size, width: int) -> int:
        return HEADER_LINES + self.maze.rows + 2

    def cell_region(self, r: int, c: int) -> Region:
        w = self.cell_width()
        return Region(1 + c * w, HEADER_LINES + 1 + r, w, 1)

    # -- reactives -------------------------------------------------------
    def _dirty(self, *regions: Region) -> None:
        for region in regions:
            self._lines.pop(region.y, None)
        if self.is_mounted:
            self.refresh(*regions)

    def watch_pose(self, old: tuple[int, int, int] | None, new: tuple[int, int, int] | None) -> None:
        self._dirty(*[self.cell_region(p[0], p[1]) for p in (old, new) if p is not None])

    def _robot_changed(self) -> None:
        if self.pose is not None:
            self._dirty(self.cell_region(self.pose[0], self.pose[1]))

    def _header_changed(self) -> None:
        self._dirty(*[Region(0, y, self.size.width, 1) for y in range(HEADER_LINES)])

    def watch_in_control(self) -> None:
        self._header_changed()
        self._robot_changed()

    def watch_alarm(self) -> None:
        self._header_changed()
        self._robot_changed()

    def watch_stuck(self) -> None:
        self._robot_changed()

    def watch_mono(self) -> None:
        self._lines.clear()
        self.refresh()

    # -- drawing ----------------------------------------------------------
    def robot_style(self) -> Style:
        if self.mono:
            return style(reverse=True, bold=True)
        bg = 160 if self.alarm else (130 if self.in_control == "human" else 25)
        return style(color=231, bgcolor=bg, bold=True)

    def cell_segment(self, r: int, c: int, w: int) -> Segment:
        pose = self.pose
        if pose is not None and (pose[0], pose[1]) == (r, c):
            glyph = TRAP if self.stuck else ARROWS[pose[2]]
            return Segment(glyph.center(w), self.robot_style())
        if not self.maze.is_free(r, c):
            return Segment(("#" if self.mono else "█") * w, style(color=244))
        if (r, c) == self.goal:
            return Segment(BALL.center(w), style(color=226, bold=True))
        if self.trap is not None and (r, c) == self.trap:
            return Segment(TRAP.center(w), style(color=196, bold=True))
        return Segment("·".center(w), style(color=240))

    def header_segments(self, y: int) -> list[Segment]:
        if y == 0:
            who = "HUMAN" if self.in_control == "human" else "ROBOT"
            style = Style(bold=True, reverse=self.in_control == "human")
            return [Segment("control: ", Style(dim=True)), Segment(f" {who} ", style)]
        if self.alarm:
            style = Style(bold=True, reverse=True) if self.mono else Style(color=c256(231), bgcolor=c256(160), bold=True)
            width = self.size.width or len(ALARM_BANNERS[0])
            text = next((b for b in ALARM_BANNERS if cell_len(b) <= width), ALARM_BANNERS[-1])
            return [Segment(text, style)]
        return []

    def render_line(self, y: int) -> Strip:
        width = self.size.width
        cached = self._lines.get(y)
        if cached is not None and cached.cell_length == width:
            return cached
        base = self.rich_style
        rows, cols = self.maze.rows, self.maze.cols
        w = self.cell_width(width)
        border = Style(color=c256(245))
        if y < HEADER_LINES:
            segs = self.header_segments(y)
        elif y == HEADER_LINES:
            segs = [Segment("┌" + "─" * (cols * w) + "┐", border)]
        elif y == HEADER_LINES + rows + 1:
            segs = [Segment("└" + "─" * (cols * w) + "┘", border)]
        elif y < HEADER_LINES + rows + 1:
            r = y - HEADER_LINES - 1
            segs = [Segment("│", border)]
            segs.extend(self.cell_segment(r, c, w) for c in range(cols))
            segs.append(Segment("│", border))
        else:
            segs = []
        strip = Strip(Segment.apply_style(segs, base)).adjust_cell_length(width, base)
        self._lines[y] = strip
        return strip

    def line_text(self) -> list[str]:
        """The view as plain text (tests)."""
        return [self.render_line(y).text for y in range(HEADER_LINES + self.maze.rows + 2)]
