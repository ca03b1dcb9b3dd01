"""Human-initiated handover: the supervisor takes and returns control with Space."""

from __future__ import annotations

from .base import HUMAN, ROBOT, HandoverController, register


@register
class HumanInitiated(HandoverController):
    """Space takes control; the robot idles while the human holds it; Space hands back."""

    name = "human"
    description = "human-initiated: Space takes control, Space hands it back"
    uses_toggle = True

    def __init__(self) -> None:
        self._holding = False

    def reset(self) -> None:
        self._holding = False

    def needs_human(self, state: int) -> bool:
        return self._holding

    def on_toggle(self) -> bool:
        self._holding = not self._holding
        return True

    @property
    def in_control(self) -> str:
        return HUMAN if self._holding else ROBOT
