"""Write the report files of a run or sweep directory (each atomically)."""

from __future__ import annotations

from pathlib import Path

from csm_pipeline.io.atomic import write_atomically
from csm_pipeline.io.run_store import write_json
from csm_pipeline.reports.documents import cycle_time_plot_png, markdown, metrics_csv

REPORT_FILES = ("report.md", "report.json", "metrics.csv", "cycle_time_vs_precision.png")
TUNE_REPORT_FILES = ("tune.md", "tune_runs.png")


def write_reports(directory: Path, summary: dict) -> list[Path]:
    contents = {
        "report.md": markdown(summary).encode(),
        "metrics.csv": metrics_csv(summary).encode(),
        "cycle_time_vs_precision.png": cycle_time_plot_png(summary),
    }
    write_json(directory / "report.json", summary)
    for name, data in contents.items():
        write_atomically(directory / name, lambda stream, data=data: stream.write(data))
    return [directory / name for name in REPORT_FILES]


def write_tune_reports(directory: Path, summary: dict) -> list[Path]:
    """``tune.md`` and ``tune_runs.png`` (``tune.json`` is written by the tune itself)."""
    from csm_pipeline.reports.tune import tune_markdown, tune_plot_png

    contents = {"tune.md": tune_markdown(summary).encode(), "tune_runs.png": tune_plot_png(summary)}
    for name, data in contents.items():
        write_atomically(directory / name, lambda stream, data=data: stream.write(data))
    return [directory / name for name in TUNE_REPORT_FILES]
