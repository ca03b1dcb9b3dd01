"""Text bars and CI whiskers (core.textbars) and the per-condition means they draw (core.analysis.summary)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.analysis.summary import condition_means
from core.textbars import axis_max, bar, whisker


def test_bar_is_full_blocks_with_an_eighth_tip():
    assert bar(0.5, 1.0, 10) == "█████"
    assert bar(0.0, 1.0, 10) == ""
    assert bar(1.0, 1.0, 10) == "█" * 10
    assert bar(0.55, 1.0, 10) == "█████▌"  # 5.5 cells
    assert bar(0.5 + 1 / 80, 1.0, 10) == "█████▏"
    assert bar(2.0, 1.0, 10) == "█" * 10  # clipped at the axis end
    assert bar(-1.0, 1.0, 10) == ""
    assert bar(None, 1.0, 10) == "" and bar(math.nan, 1.0, 10) == ""


@pytest.mark.parametrize("value", np.linspace(0, 37, 23))
def test_bar_length_is_proportional(value):
    text = bar(float(value), 40.0, 40)
    eighths = 8 * text.count("█") + ("▏▎▍▌▋▊▉".index(text[-1]) + 1 if text and text[-1] != "█" else 0)
    assert abs(eighths / 8 - value) <= 1 / 16 + 1e-9


def test_whisker_spans_the_interval_on_the_bar_axis():
    w = whisker(2.0, 5.0, 8.0, 10.0, 20)
    assert w == " " * 4 + "├" + "─" * 5 + "●" + "─" * 5 + "┤"
    assert w.index("●") == len(bar(5.0, 10.0, 20))  # the centre sits where the mean's bar ends
    assert whisker(None, 1.0, 2.0, 10.0, 20) == "" and whisker(1.0, 1.0, math.inf, 10.0, 20) == ""
    assert whisker(3.0, 3.0, 3.0, 10.0, 20) == " " * 6 + "●"
    assert len(whisker(0.0, 50.0, 200.0, 100.0, 20)) == 20  # clipped


def test_axis_max_is_round_and_above_every_value():
    assert axis_max([0.7]) == 1.0 and axis_max([12.3, 4.0]) == 20.0 and axis_max([51.0]) == 100.0
    assert axis_max([None, math.nan]) == 1.0 and axis_max([100.0]) == 100.0


def _row(p, cond, **values):
    base = {"participant": p, "condition": cond, "targets_found": None, "matches": None, "tlx": None, "sus": None,
            "handovers": None, "mean_response_s": None}
    base.update(values)
    return base


def test_condition_means_are_the_means_and_t_cis_of_each_condition():
    from scipy import stats

    robot, human = [10.0, 12.0, 17.0], [8.0, 9.0, 13.0]
    table = [_row(f"P{i}", "robot", targets_found=r) for i, r in enumerate(robot)]
    table += [_row(f"P{i}", "human", targets_found=h) for i, h in enumerate(human)]
    means = condition_means({"table": table})
    h1 = means["H1"]
    assert h1["robot"].n == 3 and h1["robot"].mean == pytest.approx(13.0)
    half = stats.t.ppf(0.975, 2) * np.std(robot, ddof=1) / math.sqrt(3)
    assert (h1["robot"].lo, h1["robot"].hi) == pytest.approx((13.0 - half, 13.0 + half))
    assert h1["human"].mean == pytest.approx(10.0)
    # No values: no mean, no interval.
    assert means["H3"]["robot"] == type(h1["robot"])(0, None, None, None)
