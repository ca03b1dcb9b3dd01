"""Glyphs and 256-colour palette shared by the widgets.

Colours are xterm-256 palette indices, so that a 256-colour terminal over SSH
shows exactly these colours (no truecolor down-sampling).
"""

from __future__ import annotations

from functools import lru_cache

from rich.color import Color
from rich.style import Style

ARROWS = ("↑", "↗", "→", "↘", "↓", "↙", "←", "↖")
"""Heading arrow for N, NE, E, SE, S, SW, W, NW."""
ACTION_LETTERS = ("L", "R", "F")
BALL = "●"
TRAP = "✖"
ROBOT_MARK = "◆"

# Confidence ramp, lowest (but not flagged) to highest: orange -> green.
RAMP_BG = (130, 172, 178, 142, 70, 28)
FLAGGED_BG = 160
"""Red: the lowest `fraction` of states, where the robot asks for help."""
# Glyph shades for the no-colour fallback, one per ramp level.
RAMP_GLYPHS = ("░", "░", "▒", "▒", "▓", "█")
FLAGGED_GLYPH = "!"


@lru_cache(maxsize=None)
def c256(n: int) -> Color:
    """A palette colour."""
    return Color.from_ansi(n)


@lru_cache(maxsize=None)
def bg_style(bg: int, fg: int = 16, bold: bool = False, underline: bool = False) -> Style:
    """Cached: styles are built once, not per cell per frame."""
    return Style(color=c256(fg), bgcolor=c256(bg), bold=bold, underline=underline)


@lru_cache(maxsize=None)
def style(**kwargs) -> Style:
    """A cached Style from keyword arguments (colours as palette numbers)."""
    for key in ("color", "bgcolor"):
        if key in kwargs and isinstance(kwargs[key], int):
            kwargs[key] = c256(kwargs[key])
    return Style(**kwargs)


def text_on(bg: int) -> int:
    """Black or white letters, whichever reads better on a ramp colour."""
    return 231 if bg in (FLAGGED_BG, 130, 28, 22, 88, 124, 52, 25, 18) else 16
