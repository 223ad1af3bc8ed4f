"""Write the report files of a run or sweep directory (each atomically)."""

from __future__ import annotations

from pathlib import Path

from csm_pipeline.io.atomic import write_atomically
from csm_pipeline.io.records import to_record
from csm_pipeline.io.run_store import (
    CYCLES_FIGURE,
    FORMAT_VERSION,
    MONTE_CARLO_FILES,
    REPORT_FILES,
    TUNE_REPORT_FILES,
    write_json,
)
from csm_pipeline.reports.documents import cycle_time_plot_png, markdown, metrics_csv
from csm_pipeline.study.results import RunResult


def write_reports(directory: Path, summary: dict) -> list[Path]:
    """The report files; with a learning controller's cycles, also the figure of its error per cycle."""
    contents = {
        "report.md": markdown(summary).encode(),
        "metrics.csv": metrics_csv(summary).encode(),
        "cycle_time_vs_precision.png": cycle_time_plot_png(summary),
    }
    if summary["cycles"]:
        from csm_pipeline.reports.cycles import cycles_plot_png  # matplotlib's second figure: only when asked for

        contents[CYCLES_FIGURE] = cycles_plot_png(summary)
    write_json(directory / "report.json", to_record(summary))
    for name, data in contents.items():
        write_atomically(directory / name, lambda stream, data=data: stream.write(data))
    return [directory / name for name in REPORT_FILES] + ([directory / CYCLES_FIGURE] if summary["cycles"] else [])


def write_tune_reports(directory: Path, summary: dict) -> list[Path]:
    """``tune.md`` and ``tune_runs.png`` (``tune.json`` is written by the tune itself)."""
    from csm_pipeline.reports.tune import tune_markdown, tune_plot_png

    contents = {"tune.md": tune_markdown(summary).encode(), "tune_runs.png": tune_plot_png(summary)}
    for name, data in contents.items():
        write_atomically(directory / name, lambda stream, data=data: stream.write(data))
    return [directory / name for name in TUNE_REPORT_FILES]


def write_monte_carlo_reports(directory: Path, samples: dict[int, list[RunResult]]) -> list[Path]:
    """The statistics over a Monte Carlo sweep's seeds (:mod:`csm_pipeline.reports.monte_carlo`):
    ``monte_carlo.md``, ``monte_carlo.json``, every seed's figures, ``monte_carlo_runs.csv``, and their plot,
    ``monte_carlo.png``."""
    from csm_pipeline.reports.monte_carlo import markdown, plot_png, runs_csv
    from csm_pipeline.study.statistics import statistics

    stats = statistics(samples)
    write_json(directory / "monte_carlo.json", {"format_version": FORMAT_VERSION, **stats})
    for name, data in (
        ("monte_carlo.md", markdown(stats).encode()),
        ("monte_carlo_runs.csv", runs_csv(samples).encode()),
        ("monte_carlo.png", plot_png(stats, samples)),
    ):
        write_atomically(directory / name, lambda stream, data=data: stream.write(data))
    return [directory / name for name in MONTE_CARLO_FILES]
