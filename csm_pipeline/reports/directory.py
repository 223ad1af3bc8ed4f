"""Reports of a run or sweep directory, from what it saved: ``csm-pipeline report DIR``.

A run directory holds ``results.json`` (one speed); a sweep directory holds one result file per
(speed, controller) under ``results/``. Either way the reports are rebuilt from those files alone.
"""

from __future__ import annotations

from pathlib import Path

from csm_pipeline.errors import OutputPathError, excerpt
from csm_pipeline.io.report_files import write_reports
from csm_pipeline.io.run_store import directory_lock, read_record
from csm_pipeline.reports.throughput import summary
from csm_pipeline.sweep import collect

RESULTS_FILE = "results.json"


_RUN_KEYS = {"task", "robot", "speed", "controllers", "plan_segments", "table"}


def saved_run_results(directory: Path) -> list[dict]:
    if (directory / "results").is_dir():
        runs = collect(directory)
    elif (directory / RESULTS_FILE).is_file():
        saved = read_record(directory / RESULTS_FILE)
        runs = saved["runs"] if "runs" in saved else [saved]  # a sweep's, or a run's
    else:
        raise OutputPathError(directory, "holds no results.json (run) or results/ folder (sweep)")
    if not isinstance(runs, list):
        raise OutputPathError(directory / RESULTS_FILE, "not a csm-pipeline results file ('runs' is not a list)")
    if not runs:
        raise OutputPathError(directory, "holds no finished results yet")
    for run in runs:
        missing = sorted(_RUN_KEYS - run.keys()) if isinstance(run, dict) else sorted(_RUN_KEYS)
        if (missing or not isinstance(run["controllers"], dict) or not run["controllers"]
                or not all(isinstance(m, dict) for m in run["controllers"].values())):
            raise OutputPathError(directory / RESULTS_FILE, f"not a csm-pipeline results file (lacks {missing[0] if missing else 'controllers'!r})")
    return runs


def report_directory(directory: Path, run_results: list[dict] | None = None) -> tuple[dict, list[Path]]:
    """Write report.md, report.json, metrics.csv and the plot into ``directory``; return the summary."""
    with directory_lock(directory, "report"):
        if run_results is not None:
            result = summary(run_results)
        else:
            runs = saved_run_results(directory)
            try:
                result = summary(runs)
            except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:  # a field of the wrong shape
                raise OutputPathError(directory, f"its saved results are not what this csm-pipeline writes "
                                                 f"({type(exc).__name__}: {excerpt(str(exc))})") from None
        return result, write_reports(directory, result)
