"""Reports of a run or sweep directory, from what it saved: ``csm-pipeline report DIR``.

A run directory holds ``results.json`` (one speed); a sweep directory holds one result file per
(speed, controller) under ``results/`` (a Monte Carlo sweep: per seed too, and its reports include the
statistics over the seeds). Either way the reports are rebuilt from those files alone.
"""

from __future__ import annotations

from pathlib import Path

from csm_pipeline.errors import OutputPathError, excerpt
from csm_pipeline.io.run_store import RESULTS_FILE, directory_lock, read_record
from csm_pipeline.io.sweep_store import collect, collect_samples
from csm_pipeline.reports.files import write_monte_carlo_reports, write_reports
from csm_pipeline.reports.throughput import summary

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
        if (
            missing
            or not isinstance(run["controllers"], dict)
            or not run["controllers"]
            or not all(isinstance(m, dict) for m in run["controllers"].values())
        ):
            raise OutputPathError(
                directory / RESULTS_FILE,
                f"not a csm-pipeline results file (lacks {missing[0] if missing else 'controllers'!r})",
            )
    return runs


def saved_samples(directory: Path) -> dict[int, list[dict]] | None:
    """A Monte Carlo sweep's run results per seed, from its folders or its ``results.json`` (None: not one)."""
    if (directory / "results").is_dir():
        return collect_samples(directory)
    saved = read_record(directory / RESULTS_FILE)
    if "samples" not in saved:
        return None
    try:
        return {int(sample["seed"]): sample["runs"] for sample in saved["samples"]}
    except (KeyError, TypeError, ValueError) as exc:
        raise OutputPathError(
            directory / RESULTS_FILE, f"not a csm-pipeline results file ('samples': {type(exc).__name__})"
        ) from None


def report_directory(
    directory: Path, run_results: list[dict] | None = None, samples: dict[int, list[dict]] | None = None
) -> tuple[dict, list[Path]]:
    """Write report.md, report.json, metrics.csv and the plot into ``directory`` (and a Monte Carlo sweep's
    statistics over ``samples``); return the summary."""
    with directory_lock(directory, "report"):
        saved = run_results is None
        if saved:
            run_results, samples = saved_run_results(directory), saved_samples(directory)
        try:
            result = summary(run_results)
            paths = write_reports(directory, result)
            if samples is not None:
                paths += write_monte_carlo_reports(directory, samples)
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:  # a field of the wrong shape
            if not saved:
                raise
            raise OutputPathError(
                directory,
                f"its saved results are not what this csm-pipeline writes ({type(exc).__name__}: {excerpt(str(exc))})",
            ) from None
        return result, paths
