"""A learning controller's cycles in the report: ``error_per_cycle.png``, the fine-move max and RMS tool-point
error of each cycle (no file I/O here; the table is :func:`~.documents.cycle_table`)."""

from __future__ import annotations

import io

from csm_pipeline.reports.documents import controller_color, mark_failed

CYCLES_FIGURE_SIZE_IN = (7.5, 4.2)


def cycles_plot_png(summary: dict) -> bytes:
    """Per learning controller (and speed, in a sweep of several), its fine-move max error (solid) and RMS error
    (dashed) against the cycle; a cycle that did not pass is marked with a black cross."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    figure = Figure(figsize=CYCLES_FIGURE_SIZE_IN, dpi=120)
    FigureCanvasAgg(figure)
    axes = figure.subplots()
    rows = summary["cycles"]
    several_speeds = len({row.speed for row in rows}) > 1
    failed_labelled = False
    for speed, name in dict.fromkeys((row.speed, row.controller) for row in rows):
        runs = [row for row in rows if (row.speed, row.controller) == (speed, name)]
        label = f"{name} ×{speed:g}" if several_speeds else name
        color = [c / 255 for c in controller_color(name)]
        for field, style, what in (("fine_max_error_mm", "-", "max"), ("fine_rms_error_mm", "--", "RMS")):
            points = [(row.cycle, getattr(row, field), row.success) for row in runs if getattr(row, field) is not None]
            if not points:
                continue
            cycles, errors, passed = zip(*points, strict=True)
            axes.plot(cycles, errors, linestyle=style, marker="o", markersize=4, color=color, label=f"{label}, {what}")
            failed = [(c, e) for c, e, ok in points if not ok]
            if failed:
                failed_labelled = mark_failed(axes, *zip(*failed, strict=True), 9, failed_labelled, "did not pass")
    axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes.set_ylim(bottom=0.0)
    axes.set_xlabel("cycle")
    axes.set_ylabel("fine-move tool-point error (mm)")
    axes.set_title(f"{summary['task']} on {summary['robot']}: fine-move error per cycle (max, RMS)", fontsize=10)
    axes.grid(True, alpha=0.3)
    axes.legend(fontsize=7)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()
