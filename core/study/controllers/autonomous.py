"""Baseline: the robot never hands over."""

from __future__ import annotations

from .base import HandoverController, register


@register
class Autonomous(HandoverController):
    """The robot always acts by itself; human keys are ignored."""

    name = "autonomous"
    description = "baseline: the robot never hands over"

    def needs_human(self, state: int) -> bool:
        return False
