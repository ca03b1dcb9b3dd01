"""Containers whose own lines (background, border, title) stay the same from frame to frame.

Textual asks every visible widget for all of its lines at every frame and
crops to the changed ones afterwards; for a bordered, titled panel that is
some thirty lines worked out again through its styles each time, about
0.2 ms a panel here, at every robot step. A container's own lines change only
when it is refreshed, restyled or resized, so `StillLines` hands back the
lines it gave last time until one of those happens.
"""

from __future__ import annotations

from textual.containers import Container, Vertical
from textual.geometry import Region
from textual.strip import Strip


class StillLines:
    """Mixin (before the Textual class): the widget's own lines, kept until it is refreshed, restyled or resized."""

    _still: tuple | None = None

    def render_lines(self, crop: Region) -> list[Strip]:
        key = (crop, self.region.size, tuple(self.get_line_filters()))
        still = self._still
        if still is not None and still[0] == key:
            return still[1]
        lines = super().render_lines(crop)
        self._still = (key, lines)
        return lines

    def refresh(self, *regions: Region, repaint: bool = True, layout: bool = False, recompose: bool = False):
        self._still = None
        return super().refresh(*regions, repaint=repaint, layout=layout, recompose=recompose)

    def notify_style_update(self) -> None:
        self._still = None
        super().notify_style_update()


class Panel(StillLines, Vertical):
    """A bordered, titled panel of the supervision view."""


class Panels(StillLines, Container):
    """The grid holding the panels."""
