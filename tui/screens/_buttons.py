"""A button for the mouse only: the keyboard path of every screen is its bindings.

A focused Textual button swallows Enter presses during its 0.2 s press
animation, so quick typists would skip nothing and stall instead; keeping
buttons out of the focus chain sends Enter to the screen's binding.
"""

from __future__ import annotations

from textual.widgets import Button


class MouseButton(Button, can_focus=False):
    """A Button that never takes the keyboard focus."""
