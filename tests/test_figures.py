"""The precision figures' layout (reports.documents.precision_plot_png): the legend inside the image whatever its
labels' length, the log precision axis labelled in plain millimetres on any span."""

import io

import matplotlib.image
import numpy as np
import pytest

from csm_pipeline.reports.documents import LEGEND_PAD, MIN_AXES_WIDTH, precision_figure, precision_plot_png


def finished(errors_mm, labels):
    figure, axes = precision_figure()
    for k, label in enumerate(labels):
        axes.plot([8.0 + k, 9.0 + k], errors_mm, marker="o", label=label)
    png = precision_plot_png(figure, axes, "a title")
    return figure, axes, png


@pytest.mark.parametrize("label_chars", [5, 45, 160])
def test_the_legend_fits_inside_the_image_beside_the_axes(label_chars):
    default_width = precision_figure()[0].bbox.width
    figure, axes, png = finished([0.8, 2.5], ["csm", "x" * label_chars, "pd-max"])
    renderer = figure.canvas.get_renderer()
    legend = axes.get_legend().get_window_extent(renderer)
    box = axes.get_window_extent(renderer)
    width = figure.bbox.width
    assert box.x1 < legend.x0 and legend.x1 == pytest.approx((1.0 - LEGEND_PAD) * width, abs=1.0)
    assert box.width >= MIN_AXES_WIDTH * default_width - 1.0  # the axes keep their width beside any legend
    assert (width > default_width) == (label_chars > 45)  # widened only for a legend the default cannot hold
    image = matplotlib.image.imread(io.BytesIO(png))
    assert image.shape[:2] == (round(figure.bbox.height), round(width))


@pytest.mark.parametrize("errors_mm", [[0.9, 1.2], [0.05, 30.0], [0.002, 0.004]])
def test_the_precision_axis_is_labelled_in_plain_millimetres(errors_mm):
    figure, axes, _ = finished(errors_mm, ["csm"])
    low, high = axes.get_ylim()
    texts = [
        (tick.get_loc(), tick.label1.get_text())
        for tick in (*axes.yaxis.get_major_ticks(), *axes.yaxis.get_minor_ticks())
    ]
    shown = [(loc, text) for loc, text in texts if low <= loc <= high and text]
    assert len(shown) >= 2  # a span under a decade still reads off the axis
    for loc, text in shown:
        assert "$" not in text and float(text) == pytest.approx(loc, rel=1e-9)
    assert np.all(np.diff(sorted(loc for loc, _ in shown)) > 0)
