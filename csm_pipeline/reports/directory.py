"""Reports of a run or sweep directory, from what it saved: ``csm-pipeline report DIR``.

A run directory holds ``results.json`` (one speed); a sweep directory holds one result file per
(speed, controller) under ``results/`` (a Monte Carlo sweep: per seed too, and its reports include the
statistics over the seeds). Either way the reports are rebuilt from those files alone.
"""

from __future__ import annotations

from pathlib import Path

from csm_pipeline.errors import OutputPathError, excerpt
from csm_pipeline.io.records import result_of
from csm_pipeline.io.run_store import RESULTS_FILE, directory_lock, read_record
from csm_pipeline.io.sweep_store import collect, collect_samples
from csm_pipeline.reports.files import write_monte_carlo_reports, write_reports
from csm_pipeline.reports.throughput import summary
from csm_pipeline.study.results import RunResult, SweepResult


def saved_results(directory: Path) -> tuple[list[RunResult], dict[int, list[RunResult]] | None]:
    """A run or sweep directory's run results, one per speed (a Monte Carlo sweep: its first seed's), and a Monte
    Carlo sweep's run results per seed (None: not one), from its folders or its ``results.json``."""
    if (directory / "results").is_dir():
        runs, samples = collect(directory, RunResult), collect_samples(directory, RunResult)
    elif (directory / RESULTS_FILE).is_file():
        saved = _saved(directory)
        runs = list(saved.runs)
        samples = None if saved.samples is None else {sample.seed: list(sample.runs) for sample in saved.samples}
    else:
        raise OutputPathError(directory, "holds no results.json (run) or results/ folder (sweep)")
    if not runs:
        raise OutputPathError(directory, "holds no finished results yet")
    return runs, samples


def _saved(directory: Path) -> SweepResult:
    """The directory's ``results.json``, read once: a sweep's, or a run's as a sweep of one speed."""
    path = directory / RESULTS_FILE
    record = read_record(path)
    if "runs" in record:
        return result_of(path, record, SweepResult)
    run = result_of(path, record, RunResult)
    return SweepResult(run.format_version, run.task, (run.speed,), (run,))


def report_directory(
    directory: Path, run_results: list[RunResult] | None = None, samples: dict[int, list[RunResult]] | None = None
) -> tuple[dict, list[Path]]:
    """Write report.md, report.json, metrics.csv and the plot into ``directory`` (and a Monte Carlo sweep's
    statistics over ``samples``); return the summary."""
    with directory_lock(directory, "report"):
        saved = run_results is None
        if saved:
            run_results, samples = saved_results(directory)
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
