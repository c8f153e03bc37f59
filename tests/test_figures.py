"""Figures: a figure's bytes do not depend on what the process drew before (one canvas per
process); they are opaque RGB of the fixed size; an unknown view is refused."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from enginehealth.inference.settings import InferenceSettings
from enginehealth.jobs.scoring import assess_results
from enginehealth.reports import canvas, figures


@pytest.fixture(scope="module")
def figure_inputs(synthetic_result):
    base = synthetic_result("medium-rpm", n_cycles=2)
    fault = synthetic_result("piston-fault", n_cycles=2, seed=7,
                             sector_gain={"piston": (135.0, 360.0, 3.0)})
    a = assess_results([base, fault], {"medium-rpm": base, "piston-fault": base},
                       InferenceSettings.default())
    return fault, base, a.traces["piston-fault"], a.traces["medium-rpm"]


def _draw(tmp_path, inputs, view: str, tag: str) -> bytes:
    d = tmp_path / tag
    d.mkdir(exist_ok=True)
    figures.write_figures(d, *inputs, (2.3, 4.5, 7.1), views=[view])
    return (d / view).read_bytes()


@pytest.mark.parametrize("view", figures.FIGURE_NAMES)
def test_a_figure_does_not_depend_on_the_figures_drawn_before(tmp_path, monkeypatch,
                                                              figure_inputs, view):
    fresh = _draw(tmp_path, figure_inputs, view, "fresh")
    fault, base, trace, base_trace = figure_inputs
    # every other view, and a healthy scenario (no baseline lines, no legend entry)
    for other in figures.FIGURE_NAMES:
        _draw(tmp_path, (base, base, base_trace, base_trace), other, "healthy")
        if other != view:
            _draw(tmp_path, figure_inputs, other, "others")
    assert _draw(tmp_path, figure_inputs, view, "again") == fresh


def test_views_drawn_together_on_one_canvas_equal_each_drawn_alone(tmp_path, figure_inputs):
    """write_figures reuses one canvas for a scenario's views: nothing carries over."""
    figures.write_figures(tmp_path / "all", *figure_inputs, (2.3, 4.5, 7.1)) if (
        (tmp_path / "all").mkdir() is None) else None
    for view in figures.FIGURE_NAMES:
        alone = _draw(tmp_path, figure_inputs, view, f"alone-{view}")
        assert (tmp_path / "all" / view).read_bytes() == alone, view


def test_figures_are_opaque_rgb_of_the_fixed_size(tmp_path, figure_inputs):
    fault, base, _, _ = figure_inputs
    canvas_ = figures.new_canvas()
    figures.plot_vibration(tmp_path / "v.png", fault, base, canvas_)
    # every pixel opaque, so storing RGB only loses nothing
    assert (np.asarray(canvas_.renderer.buffer_rgba())[..., 3] == 255).all()
    for name in figures.FIGURE_NAMES:
        figures.write_figures(tmp_path, *figure_inputs, (2.3, 4.5, 7.1), views=[name])
    for name in figures.FIGURE_NAMES:
        with Image.open(tmp_path / name) as im:
            assert im.mode == "RGB"
            assert im.size == (round(canvas.FIGSIZE_IN[0] * canvas.DPI),
                               round(canvas.FIGSIZE_IN[1] * canvas.DPI))


def test_unknown_view_is_refused(tmp_path, figure_inputs):
    with pytest.raises(ValueError, match="unknown view"):
        figures.write_figures(tmp_path, *figure_inputs, (2.3, 4.5, 7.1), views=["x.png"])
