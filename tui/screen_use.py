"""How much of the terminal carries content: the share of cells that show something.

A cell counts when it shows a character that is neither blank nor a line of a
panel border (box drawing, U+2500-U+257F), or when its background differs
from the screen's own (a coloured map cell, a card face, the footer). Border
and padding cells, and the empty rest of a panel, do not count. Used by
`benchmarks/bench_render.py` and the layout tests.
"""

from __future__ import annotations

from typing import Any
import os
COUNT_BG = not os.environ.get("TEXTONLY")


def _is_box(ch: str) -> bool:
    return len(ch) == 1 and 0x2500 <= ord(ch) <= 0x257F


def content_share(app: Any) -> float:
    """Share (0..1) of the app's screen cells that carry content, from a full compositor render."""
    screen = app.screen
    width, height = app.size
    background = screen.styles.background.rich_color
    used = 0
    for strip in screen._compositor.render_strips():
        for segment in strip:
            text, style = segment.text, segment.style
            bg = style.bgcolor if style is not None else None
            coloured = COUNT_BG and bg is not None and bg != background
            for ch in text:
                if coloured or not (ch.isspace() or _is_box(ch)):
                    used += 1
    return used / max(1, width * height)
