"""Reusable Textual widgets of the supervision screen (demo and study)."""

from .cards import CardBoard
from .grid import GridView
from .heatmap import HeatmapView
from .status import StatusBar
from .supervision import SupervisionView

__all__ = ["CardBoard", "GridView", "HeatmapView", "StatusBar", "SupervisionView"]
