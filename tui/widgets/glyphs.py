"""Glyphs shared by the widgets. Colours are not here: they are theme variables in the .tcss files."""

from __future__ import annotations

ARROWS = ("↑", "↗", "→", "↘", "↓", "↙", "←", "↖")
"""Heading arrow for N, NE, E, SE, S, SW, W, NW."""
ACTION_LETTERS = ("L", "R", "F")
BALL = "●"
TRAP = "✖"
ROBOT_MARK = "◆"
RAMP_GLYPHS = ("░", "░", "▒", "▒", "▓", "▓", "█", "█")
"""Glyph shade of each of the eight ramp levels, for the no-colour mode (and the legend there)."""
LEVEL_BARS = ("▁", "▂", "▃", "▄", "▅", "▆", "▇", "█")
"""Bar of each ramp level: the rest of a map cell larger than its label is filled with it, so the
level also reads by height, without colour."""
FLAGGED_GLYPH = "!"
"""Marks a flagged state in every mode, beside its colour."""


def follow(origin: int, span: int, total: int, at: int) -> int:
    """First row (or column) of a window of `span` over `total` that keeps `at` in view.

    The window moves only when `at` comes within a quarter of the span of its
    edge, and then recentres on it, so a scrolling map redraws whole only now
    and then.
    """
    if span >= total:
        return 0
    margin = span // 4
    if origin + margin <= at <= origin + span - 1 - margin:
        return origin
    return max(0, min(total - span, at - span // 2))
