"""Textual's footer, rebuilt only when what it shows has changed.

Textual's `Footer` recomposes (removes and mounts one widget per key) every
time the screen's bindings are updated, which happens on every focus change
and every `refresh_bindings()`: a survey page moving focus through its
answers rebuilds the same keys dozens of times, and a round screen under
load spends event-loop time on it between a key and its frame. This footer
keeps Textual's look and behaviour (it is a `Footer`: the same CSS, the same
widgets) and skips a rebuild whose keys, labels, enabled states and
tooltips are the ones already shown.

Written against Textual 8.2.8 (and checked on 7.0, the lowest release
supported): beyond the documented API it reads `Footer._bindings_ready`,
the flag Textual's `Footer.compose` itself reads before it shows any key.
"""

from __future__ import annotations

from typing import Any

from textual.app import ComposeResult
from textual.widgets import Footer


class SteadyFooter(Footer):
    """A `Footer` that recomposes only when the keys it would show differ from the ones it shows."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._shown: tuple[object, ...] | None = None

    def _shows(self) -> tuple[object, ...] | None:
        """Everything `Footer.compose` reads, as one comparable value (None before the bindings are ready)."""
        if not self._bindings_ready:  # Textual 8.2.8: private, see the module's docstring
            return None
        keys = tuple(
            (binding.key, self.app.get_key_display(binding), binding.description, binding.action,
             enabled, tooltip, binding.tooltip,
             None if binding.group is None else (binding.group.description, binding.group.compact))
            for (_, binding, enabled, tooltip) in self.screen.active_bindings.values()
            if binding.show
        )
        palette = (self.show_command_palette and self.app.ENABLE_COMMAND_PALETTE,
                   self.app.COMMAND_PALETTE_BINDING)
        return keys, palette

    def compose(self) -> ComposeResult:
        self._shown = self._shows()
        yield from super().compose()

    async def recompose(self) -> None:
        if not self.is_attached:
            return  # as Textual's own recompose: a footer whose screen has gone shows nothing
        if self._shown is not None and self._shows() == self._shown:
            return
        await super().recompose()
