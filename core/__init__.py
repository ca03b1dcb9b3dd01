"""Headless engine of confidence-handover.

Never imports Textual or Rich (checked by tests/core/test_headless.py): the
engine, the evaluation, the round engine, the controllers and the analysis run
without a terminal UI.
"""

__version__ = "0.1.0"
