"""What every line-API widget of the supervision screen needs of its styles.

`render_line` runs for every changed line at every robot step, and asking a
widget for its own style walks the DOM. `LineStyles` keeps that style until
the theme changes, and then lets the widget drop whatever it drew with the
old colours (`forget_drawing`).
"""

from __future__ import annotations

from rich.style import Style


class LineStyles:
    """Mixin (before `Widget`): the widget's own style, cached; component styles by name."""

    _base: Style | None = None

    def _base_style(self) -> Style:
        """The widget's own style (cached until the theme changes)."""
        if self._base is None:
            self._base = self.rich_style
        return self._base

    def _style(self, name: str, partial: bool = True) -> Style:
        return self.get_component_rich_style(name, partial=partial)

    def forget_drawing(self) -> None:
        """Drop cached lines and segments: they carry the old theme's colours."""

    def notify_style_update(self) -> None:
        self._base = None
        self.forget_drawing()
        super().notify_style_update()
