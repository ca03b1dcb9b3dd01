"""Eight small confidence maps, one per heading, drawn with Textual's line API.

Every evaluable state is one two-character cell: coloured by its confidence
rank under the chosen metric and lettered with the policy's greedy action
(L/R/F). The states the handover rule flags (the lowest `fraction`) are red
and marked ``!``; the robot's own state is marked ``◆``. In no-colour mode the
colours become glyph shades (░▒▓█), so the map still reads on a monochrome
terminal.

When the robot moves only the two cells it left and entered are repainted
(``refresh(Region)``), which keeps the bytes per robot step small.
"""

from __future__ import annotations

from typing import Any

from rich.segment import Segment
from rich.style import Style
from textual.geometry import Region, Size
from textual.reactive import reactive
from textual.strip import Strip
from textual.widget import Widget

from core.sim.layout import HEADINGS
from core.sim.trigger import DEFAULT_FRACTION
from core.sim.world import N_HEADINGS, pose_of

from .glyphs import (
    ACTION_LETTERS,
    ARROWS,
    BALL,
    FLAGGED_BG,
    FLAGGED_GLYPH,
    RAMP_BG,
    RAMP_GLYPHS,
    ROBOT_MARK,
    TRAP,
    bg_style,
    style,
    text_on,
)

CELL_W = 2
LEGEND_LINES = 3
N_MAPS = N_HEADINGS
"""One map per heading."""
FLAGGED = -1
"""Level of a flagged (unconfident) state."""
BLOCKED = -2
"""Level of a non-evaluable cell (obstacle, goal, trap)."""


def confidence_levels(policy: Any, metric: str, fraction: float, n_levels: int = len(RAMP_BG)) -> tuple[int, ...]:
    """Per-state display level: FLAGGED, BLOCKED, or 0..n_levels-1 by score rank.

    Ranks rather than raw scores, because the four metrics live on very
    different scales (visit counts against Q-value gaps).
    """
    import numpy as np

    evaluable = np.asarray(policy.evaluable, dtype=bool)
    flagged = np.asarray(policy.unconfident(metric, fraction), dtype=bool) & evaluable
    scores = np.asarray(policy.scores[metric], dtype=float)
    levels = np.full(evaluable.shape, BLOCKED, dtype=np.int64)
    levels[flagged] = FLAGGED
    rest = np.flatnonzero(evaluable & ~flagged)
    if rest.size:
        vals = np.nan_to_num(scores[rest], nan=-np.inf)
        order = np.argsort(vals, kind="stable")
        rank = np.empty(rest.size, dtype=np.int64)
        rank[order] = np.arange(rest.size)
        levels[rest] = (rank * n_levels) // rest.size
    return tuple(int(v) for v in levels)


class HeatmapView(Widget):
    """Per-heading confidence maps of a policy, with the robot's state marked."""

    DEFAULT_CSS = """
    HeatmapView { height: auto; }
    """

    metric: reactive[str] = reactive("hucb")
    """Confidence metric shown (a key of `policy.scores`)."""
    fraction: reactive[float] = reactive(DEFAULT_FRACTION)
    """Share of evaluable states flagged as unconfident."""
    robot_state: reactive[int | None] = reactive(None, repaint=False)
    """The robot's state, marked on the map of its heading (None: not shown)."""
    mono: reactive[bool] = reactive(False)
    """Glyph shades instead of colours (no-colour terminals)."""

    def __init__(
        self,
        policy: Any,
        metric: str = "hucb",
        fraction: float = DEFAULT_FRACTION,
        mono: bool = False,
        *,
        name: str | None = None,
        id: str | None = None,
        classes: str | None = None,
    ) -> None:
        super().__init__(name=name, id=id, classes=classes)
        self.policy = policy
        layout = policy.layout
        self._rows, self._cols = layout.rows, layout.cols
        self._obstacle = tuple(not layout.is_free(r, c) for r in range(self._rows) for c in range(self._cols))
        env = policy.env
        self._goal = env.goal
        self._trap = env.trap
        self._actions = tuple(int(a) for a in policy.actions)
        self._levels: tuple[int, ...] = ()
        self._lines: dict[int, Strip] = {}
        self.set_reactive(HeatmapView.metric, metric)
        self.set_reactive(HeatmapView.fraction, float(fraction))
        self.set_reactive(HeatmapView.mono, bool(mono))
        self._recompute()

    # -- state ------------------------------------------------------------
    @property
    def levels(self) -> tuple[int, ...]:
        """Display level of every state (see `confidence_levels`)."""
        return self._levels

    @property
    def flagged_count(self) -> int:
        return sum(1 for v in self._levels if v == FLAGGED)

    def _recompute(self) -> None:
        self._levels = confidence_levels(self.policy, self.metric, self.fraction)
        self._lines.clear()

    def watch_metric(self) -> None:
        self._recompute()
        self.refresh()

    def watch_fraction(self) -> None:
        self._recompute()
        self.refresh()

    def watch_mono(self) -> None:
        self._lines.clear()
        self.refresh()

    def watch_robot_state(self, old: int | None, new: int | None) -> None:
        # Repaint only the cells the robot left and entered.
        regions = [r for r in (self.state_region(old), self.state_region(new)) if r is not None]
        for region in regions:
            self._lines.pop(region.y, None)
        if regions and self.is_mounted:
            self.refresh(*regions)

    # -- geometry ---------------------------------------------------------
    @property
    def map_width(self) -> int:
        return self._cols * CELL_W

    def maps_per_row(self, width: int | None = None) -> int:
        """8, 4, 2 or 1 maps side by side: the most that fit the width."""
        width = self.size.width if width is None else width
        for n in (8, 4, 2):
            if n * self.map_width + (n - 1) <= width:
                return n
        return 1

    def needed_height(self, width: int) -> int:
        blocks = -(-N_MAPS // self.maps_per_row(width))
        return blocks * (self._rows + 1) + LEGEND_LINES

    def get_content_height(self, container: Size, viewport: Size, width: int) -> int:
        return self.needed_height(width)

    def get_content_width(self, container: Size, viewport: Size) -> int:
        fit = self.maps_per_row(container.width)
        return fit * self.map_width + (fit - 1)

    def state_region(self, state: int | None) -> Region | None:
        """Content region of a state's cell, or None."""
        if state is None or state < 0:
            return None
        r, c, h = pose_of(state, self._cols)
        per_row = self.maps_per_row()
        block, j = divmod(h, per_row)
        return Region(j * (self.map_width + 1) + c * CELL_W, block * (self._rows + 1) + 1 + r, CELL_W, 1)

    # -- drawing ----------------------------------------------------------
    def cell_segment(self, state: int) -> Segment:
        """Text and style of one state's cell."""
        cell = state // N_MAPS
        r, c = divmod(cell, self._cols)
        mono = self.mono
        if self._obstacle[cell]:
            return Segment("##" if mono else "██", style(color=240))
        if (r, c) == self._goal:
            return Segment(" " + BALL, style(color=226, bold=True))
        if self._trap is not None and (r, c) == self._trap:
            return Segment(" " + TRAP, style(color=196, bold=True))
        letter = ACTION_LETTERS[self._actions[state]]
        level = self._levels[state]
        robot = state == self.robot_state
        if level == FLAGGED:
            text = (ROBOT_MARK if robot else FLAGGED_GLYPH) + letter
            if mono:
                return Segment(text, style(reverse=True, bold=True, underline=robot))
            return Segment(text, bg_style(FLAGGED_BG, 231, True, robot))
        if mono:
            text = (ROBOT_MARK if robot else RAMP_GLYPHS[level]) + letter
            return Segment(text, style(bold=robot, reverse=robot))
        bg = RAMP_BG[level]
        text = (ROBOT_MARK if robot else " ") + letter
        return Segment(text, bg_style(bg, 231 if robot else text_on(bg), robot, robot))

    def _title(self, h: int) -> str:
        return f"{HEADINGS[h]} {ARROWS[h]}"

    def _legend(self, i: int) -> list[Segment]:
        plain = Style()
        if i == 0:
            pct = round(self.fraction * 100, 1)
            pct_txt = f"{pct:g}%"
            return [Segment(f"metric {self.metric} · flagged {pct_txt} ({self.flagged_count} states)", plain)]
        if i == 1:
            segs = [Segment("low ", plain)]
            if self.mono:
                segs.append(Segment(FLAGGED_GLYPH, Style(reverse=True)))
                segs.append(Segment("".join(dict.fromkeys(RAMP_GLYPHS)), plain))
            else:
                segs.append(Segment(FLAGGED_GLYPH, bg_style(FLAGGED_BG, 231, bold=True)))
                segs.extend(Segment(" ", bg_style(bg)) for bg in RAMP_BG)
            segs.append(Segment(" high  ", plain))
            segs.append(Segment("!", Style(bold=True)))
            segs.append(Segment("=asks for help", plain))
            return segs
        return [Segment(f"{ROBOT_MARK}=robot  L/R/F=policy action", plain)]

    def render_line(self, y: int) -> Strip:
        width = self.size.width
        cached = self._lines.get(y)
        if cached is not None and cached.cell_length == width:
            return cached
        base = self.rich_style
        per_row = self.maps_per_row(width)
        blocks = -(-N_MAPS // per_row)
        block_h = self._rows + 1
        segs: list[Segment] = []
        if y < blocks * block_h:
            block, within = divmod(y, block_h)
            for j in range(per_row):
                h = block * per_row + j
                if h >= N_MAPS:
                    break
                if j:
                    segs.append(Segment(" "))
                if within == 0:
                    segs.append(Segment(self._title(h).ljust(self.map_width), Style(bold=True)))
                else:
                    row_base = ((within - 1) * self._cols) * N_MAPS + h
                    segs.extend(self.cell_segment(row_base + c * N_MAPS) for c in range(self._cols))
        elif y - blocks * block_h < LEGEND_LINES:
            segs = self._legend(y - blocks * block_h)
        strip = Strip(Segment.apply_style(segs, base)).adjust_cell_length(width, base)
        self._lines[y] = strip
        return strip

    def line_text(self) -> list[str]:
        """The whole map as plain text, a line a row (tests and screenshots)."""
        height = self.needed_height(self.size.width or 200)
        return [self.render_line(y).text for y in range(height)]
