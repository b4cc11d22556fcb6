"""The selection figure with five processes (31 situations): the title stays above the
panels and every panel is labelled with letters (it said "(27)" after "(z)", and the
title ran over the first row)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from minibus.experiments.figures import panel_label, selection


def test_panel_labels_go_on_with_letters():
    assert [panel_label(i) for i in (0, 25, 26, 27, 30, 51, 52)] == ["a", "z", "aa", "ab", "ae", "az", "ba"]


@pytest.mark.slow
def test_five_process_selection_figure_keeps_its_title_above_the_panels(tmp_path):
    actions = ["sleep", "eat", "drink", "play", "cuddle"]
    n = 2 ** len(actions) - 1
    t = np.arange(0.0, 60.0)
    result = SimpleNamespace(
        series={"t": t, "curves": np.zeros((n, len(actions), t.size)), "stimulus_time": 10.0, "reward_time": 30.0},
        metrics={"situations": [{"deficits": ["fatigue", "hunger"], "correct": True}] * n, "correct": n, "total": n},
    )
    fig = selection(result, tmp_path / "selection.png", SimpleNamespace(action_names=actions))
    assert (tmp_path / "selection.png").stat().st_size > 0
    canvas = FigureCanvasAgg(fig)  # the figure as saved (its pyplot canvas is closed)
    canvas.draw()
    renderer = canvas.get_renderer()
    title = fig._suptitle.get_window_extent(renderer)
    panels = [ax for ax in fig.axes if ax.axison]
    assert len(panels) == n
    top = max(ax.get_tightbbox(renderer).y1 for ax in panels)
    assert title.y0 >= top, (title, top)  # the title does not overlap any panel (its own title included)
    labels = [ax.get_title().split(")")[0] + ")" for ax in panels]
    assert labels[25:27] == ["(z)", "(aa)"] and labels[-1] == "(ae)"
