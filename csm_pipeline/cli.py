"""The ``csm-pipeline`` command line: parses options and calls one function per command.

Errors the user can cause (:class:`~csm_pipeline.errors.CsmPipelineError`) print one line,
``error: <message>``, on stderr and exit with code 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from csm_pipeline import __version__
from csm_pipeline.errors import CsmPipelineError

USAGE_ERROR_EXIT = 2
INTERRUPTED_EXIT = 130


class _Group(click.Group):
    """A click group that turns the project's errors into one-line messages with exit code 2."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except CsmPipelineError as exc:
            if ctx.params.get("debug"):
                raise
            click.echo(f"error: {exc}", err=True)
            sys.exit(USAGE_ERROR_EXIT)
        except KeyboardInterrupt:
            if ctx.params.get("debug"):
                raise
            click.echo("interrupted: what finished is saved (a sweep resumes with the same command)", err=True)
            sys.exit(INTERRUPTED_EXIT)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="csm-pipeline")
@click.option("--debug", is_flag=True, help="Show tracebacks instead of one-line error messages.")
def cli(debug: bool) -> None:
    """Configuration Space Method (Raibert & Horn 1978) for fast manipulation, in Drake."""


def _option_group(*options):
    """One decorator applying several click options, in the order given (as they show in --help)."""
    def apply(command):
        for option in reversed(options):
            command = option(command)
        return command
    return apply


_split_speed_options = _option_group(
    click.option("--gross-speed", type=float, default=None,
                 help="Speed factor of the gross moves [default: --speed; in a sweep, the swept speed]."),
    click.option("--fine-speed", type=float, default=None,
                 help="Speed factor of the fine moves [default: --speed; in a sweep, the swept speed]."),
)


@cli.command()
@click.argument("robot", nargs=-1)
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON instead of a table.")
def robots(robot: tuple[str, ...], as_json: bool) -> None:
    """List robots: name, DOF, joint types, source.

    With no ROBOT, the shipped ones. Each ROBOT is a shipped name or a path to a robot.yaml, .urdf or .sdf
    file; given robots also get their joint limits table.
    """
    from csm_pipeline.robots import load_robot, shipped_robot_names

    specs = [load_robot(name).spec for name in (robot or shipped_robot_names())]
    if as_json:
        click.echo(json.dumps([spec.to_dict() for spec in specs], indent=2))
        return
    rows = [("name", "DOF", "joints", "source")]
    rows += [(s.name, str(s.num_joints), s.joint_types, s.source) for s in specs]
    click.echo(format_table(rows))
    for spec in specs if robot else ():
        click.echo(f"\n{spec.title} ({spec.name}): tool frame {spec.tool_frame!r}, gravity {list(spec.gravity_mps2)} m/s^2")
        click.echo(format_table(joint_limit_rows(spec)))


@cli.command()
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON instead of a table.")
def tasks(as_json: bool) -> None:
    """List the shipped tasks: name (the file stem), robot, steps, title."""
    from csm_pipeline.tasks import load_task, shipped_task_names

    summaries = [load_task(name).to_dict() for name in shipped_task_names()]
    if as_json:
        click.echo(json.dumps(summaries, indent=2))
        return
    rows = [("name", "robot", "steps", "gross", "fine", "title")]
    rows += [(t["name"], t["robot"], str(t["steps"]), str(t["step_counts"]["gross"]), str(t["step_counts"]["fine"]),
              t["title"]) for t in summaries]
    click.echo(format_table(rows))


@cli.command()
@click.argument("task")
@click.option("--speed", type=float, default=1.0, show_default=True,
              help="Speed factor s: velocity limits x s, acceleration x s^2, jerk x s^3; torque limits never scale.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON (q sampled at 100 Hz).")
@click.option("--torque-model", type=click.Choice(["exact", "table"]), default="exact", show_default=True,
              help="The torque constraint's arm model: Drake's exact inverse dynamics, or the configuration-space "
                   "table (cached; levels as for run), looked up multilinearly.")
@_split_speed_options
def plan(task: str, speed: float, as_json: bool, torque_model: str, gross_speed, fine_speed) -> None:
    """Time TASK (a shipped task name or a task .yaml path): gross moves by TOPP-RA, fine moves by Ruckig.

    Both kinds are torque-limited, and every sample at 1 kHz is verified within the position, velocity,
    acceleration and torque limits. The table gives, per step, the peak |value| / limit and the joint where
    it occurs.
    """
    from csm_pipeline.experiment import plan_with

    summary = plan_with(task, speed, torque_model, gross_speed=gross_speed, fine_speed=fine_speed).to_dict()
    if as_json:
        click.echo(json.dumps(summary))
        return
    click.echo(f"{summary['task']} on {summary['robot']} at speed {summary['gross_speed']:g} (gross), "
               f"{summary['fine_speed']:g} (fine): motion time {summary['motion_time_s']:.3f} s")
    click.echo(format_table(plan_rows(summary)))
    click.echo("bound: torque-limited duration (gross: time-optimal along the path; fine: the Ruckig timing "
               "with only the torque limit)")


_world_options = _option_group(
    click.option("--world", type=click.Choice(["ideal", "realistic"]), default=None,
                 help="The simulated arm: realistic (flexible drives, friction, motor encoders, delay; the default "
                      "when the robot states its drives) or ideal (rigid, exact sensing, no delay)."),
    click.option("--model-error", type=float, default=0.1, show_default=True,
                 help="Model error F: the world's link masses and inertias scaled by factors in [1-F, 1+F], centres "
                      "of mass moved by up to F x the link's extent (seeded by --seed); 0 <= F < 0.5."),
    click.option("--friction-error", type=float, default=0.3, show_default=True,
                 help="Realistic world: its drives' Coulomb and viscous friction = the datasheet's x factors in "
                      "[1-F, 1+F] (seeded; --model-error scales stiffness, damping and motor inertia likewise); "
                      "0 <= F < 1."),
    click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
                 help="Seed of the model-error draw (and of the encoder noise, if any)."),
)

_CONTROLLER_HELP = ("csm, csm-1978 (the paper's design: its table M = 8, nearest, 16 bit, and its 20 rad/s servo), "
                    "pd, stanford, computed-torque, or all (pd-max: pd, at max).")

_servo_options = _option_group(
    click.option("--bandwidth", default="max", show_default=True, metavar="W|W1,...,Wn|max|Fmax",
                 help="Servo bandwidth of every controller but csm-1978: W rad/s for every joint, one per joint, "
                      "or max: per joint the highest its own sampled loop allows with a 3 dB gain margin "
                      "(Fmax: a fraction of it, e.g. 0.5max; 20 is the paper's low-gain servo)."),
    click.option("--drive-feedforward", default="friction,transmission", show_default=True,
                 metavar="TERM[,TERM...]|none",
                 help="Realistic world: what csm and computed-torque add from the datasheet's drives: friction "
                      "(b v_d + tau_c tanh(v_d / v_s)), transmission (the motor setpoint ahead of the link by "
                      "K^-1 tau_model), or none."),
)


def _note_aliases(controllers: str) -> None:
    from csm_pipeline.experiment import alias_notes

    for line in alias_notes(controllers):
        click.echo(f"note: {line}", err=True)


_cluster_options = _option_group(
    click.option("--scheduler", default=None, metavar="ADDRESS",
                 help="Run the jobs on the workers of the running Dask scheduler at ADDRESS (e.g. "
                      "tcp://scheduler-host:8786; needs the cluster extra) instead of local worker processes. "
                      "An unreachable scheduler is an error after at most 10 s, a scheduler without workers after "
                      "10 s more. Results are the same as local ones, job for job."),
    click.option("--model-error-samples", type=int, default=None, metavar="K",
                 help="Monte Carlo over model error: every point on K seeded worlds, seeds --seed ... --seed+K-1 "
                      "(0 ... K-1 by default); success rate, median and 95th percentile (nearest rank) per "
                      "controller and speed."),
)


_payload_options = _option_group(
    click.option("--payload-knowledge", type=click.Choice(["none", "declared"]), default="declared", show_default=True,
                 help="What the controllers are told of the part at grasp: its declared inertial parameters (csm "
                      "adds the table's payload terms, stanford their G and J_ii, computed-torque adds the part to "
                      "its model) or nothing."),
    click.option("--payload-error", type=float, default=0.0, show_default=True,
                 help="Declared part mass and inertia = the true ones x (1 + F), -0.5 < F < 1."),
)


_recording_options = _option_group(
    click.option("--spawn", is_flag=True, help="Also open a Rerun viewer on the recording."),
    click.option("--connect", "connect_url", default=None, metavar="URL",
                 help="Also stream to a running Rerun viewer at URL (e.g. rerun+http://127.0.0.1:9876/proxy)."),
    click.option("--no-record", is_flag=True, help="Do not write recording.rrd."),
)


def _out_directory(ctx, param, value: str | None) -> Path | None:
    """--out names a directory; '' (what a shell passes for an unset variable) is refused, not taken as the
    current directory (``--out .`` says that)."""
    if value is None:
        return None
    if not value.strip():
        raise click.BadParameter("'' names no directory (use --out . for the current one)", ctx=ctx, param=param)
    return Path(value)


def _warn(message: str) -> None:
    click.echo(f"warning: {message}", err=True)


def _say(message: str) -> None:
    """Progress notes, on stderr and only for a person at a terminal (logs and pipes stay clean)."""
    if sys.stderr.isatty():
        click.echo(message, err=True)


@cli.command()
@click.argument("task")
@click.option("--speed", type=float, default=1.0, show_default=True, help="Speed factor s of the plan.")
@click.option("--controller", "controllers", default="all", show_default=True, metavar="NAME[,NAME...]",
              help=_CONTROLLER_HELP)
@click.option("--levels", type=int, default=None, help="Table levels per dimension [default: the most within 65,536 cells: 16 for the Stanford arm, 9 for the UR5].")
@click.option("--lookup", type=click.Choice(["nearest", "multilinear"]), default="multilinear", show_default=True,
              help="csm's and stanford's lookup in the run's table (csm-1978 always reads the paper's table nearest).")
@click.option("--out", "out_dir", type=str, default=None, callback=_out_directory,
              help="Run directory [default: a new runs/<task>-<timestamp>/].")
@click.option("--encoder-noise", type=float, default=0.0, show_default=True, help="Encoder noise std, rad (m).")
@click.option("--encoder-resolution", type=float, default=0.0, show_default=True,
              help="Encoder quantisation step, rad (m); 0 = exact.")
@click.option("--no-cache", is_flag=True, help="Neither read nor write the table and plan caches.")
@click.option("--torque-model", type=click.Choice(["exact", "table"]), default="exact", show_default=True,
              help="The planner's torque constraint: Drake's exact inverse dynamics or the table (multilinear).")
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="Worker processes the controllers' simulations share [default: cores; 1: one after another here].")
@_split_speed_options
@_servo_options
@_world_options
@_payload_options
@_recording_options
def run(task, speed, controllers, levels, lookup, out_dir, encoder_noise, encoder_resolution, no_cache,
        torque_model, jobs, gross_speed, fine_speed, bandwidth, drive_feedforward, world, model_error, friction_error,
        seed, payload_knowledge, payload_error, spawn, connect_url, no_record) -> None:
    """Plan TASK at --speed and execute it in Drake under each controller; write results.json.

    Prints, per controller: success, cycle time (motion + settle waits + dwells), fine-move tracking error
    (max, RMS) and place error of the tool point in mm, peak |τ|/limit and the fraction of saturated ticks.
    """
    from csm_pipeline.experiment import RunRequest, execute_run
    from csm_pipeline.reports.run_table import LEGEND, run_rows, run_verdict

    request = RunRequest.from_options(
        task=task, speed=speed, controllers=controllers, levels=levels, lookup=lookup, bandwidth=bandwidth,
        drive_feedforward=drive_feedforward, seed=seed, encoder_noise=encoder_noise,
        encoder_resolution=encoder_resolution, use_cache=not no_cache, torque_model=torque_model, world=world,
        model_error=model_error, friction_error=friction_error, gross_speed=gross_speed, fine_speed=fine_speed,
        payload_knowledge=payload_knowledge, payload_error=payload_error,
    )
    _note_aliases(controllers)
    if connect_url is not None:
        from csm_pipeline.recording import check_viewer_url

        check_viewer_url(connect_url)

    def record(outcome, run_dir: Path) -> Path | None:
        from csm_pipeline.recording import RECORDING_FILE, record_run  # Rerun (and pyarrow): only to record

        return record_run(outcome, run_dir / RECORDING_FILE, spawn=spawn, connect_url=connect_url, warn=_warn)

    with _SimulationBar() as simulated:
        outcome, run_dir, recording = execute_run(request, out_dir, progress=_say, jobs=jobs, warn=_warn,
                                                  simulated=simulated, record=None if no_record else record)
    click.echo(format_table(run_rows(outcome.results)))
    click.echo(LEGEND)
    click.echo(run_verdict(outcome.results))
    click.echo(f"results: {run_dir / 'results.json'}; reports: {run_dir / 'report.md'}")
    if not no_record:
        click.echo(f"recording: {recording}")


@cli.command()
@click.argument("task")
@click.option("--speeds", default="0.5,1,1.5,2,3,4", show_default=True, metavar="S[,S...]", help="Speed factors.")
@click.option("--controller", "controllers", default="all", show_default=True, metavar="NAME[,NAME...]",
              help=_CONTROLLER_HELP)
@click.option("--levels", type=int, default=None, help="Table levels per dimension [default: the most within 65,536 cells: 16 for the Stanford arm, 9 for the UR5].")
@click.option("--lookup", type=click.Choice(["nearest", "multilinear"]), default="multilinear", show_default=True,
              help="csm's and stanford's lookup in the run's table (csm-1978 always reads the paper's table nearest).")
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="Local worker processes [default: cores; not with --scheduler].")
@click.option("--out", "out_dir", type=str, default=None, callback=_out_directory,
              help="Sweep directory; name an existing one to resume it [default: a new runs/<task>-sweep-<timestamp>/].")
@click.option("--torque-model", type=click.Choice(["exact", "table"]), default="exact", show_default=True,
              help="The planner's torque constraint: Drake's exact inverse dynamics or the table (multilinear).")
@_split_speed_options
@_servo_options
@_world_options
@_cluster_options
@_payload_options
@_recording_options
def sweep(task, speeds, controllers, levels, lookup, jobs, out_dir, torque_model, gross_speed, fine_speed, bandwidth,
          drive_feedforward, world, model_error, friction_error, seed, scheduler, model_error_samples,
          payload_knowledge, payload_error, spawn, connect_url, no_record) -> None:
    """Run TASK at each speed under each controller in parallel; resumable; throughput reports.

    Each (speed, controller) result is saved as it finishes; re-running the same command with the same --out
    skips the finished ones. With --model-error-samples K every point runs on K seeded worlds and
    monte_carlo.md gives the statistics over them (report.md and the recording: the first seed's world).
    """
    from csm_pipeline import sweep as sweeps
    from csm_pipeline.experiment import RunRequest
    from csm_pipeline.recording import RECORDING_FILE, check_viewer_url, record_sweep

    request = sweeps.SweepRequest(
        run=RunRequest.from_options(task=task, controllers=controllers, levels=levels, lookup=lookup,
                                    bandwidth=bandwidth, drive_feedforward=drive_feedforward,
                                    torque_model=torque_model, world=world, model_error=model_error,
                                    friction_error=friction_error, seed=seed, gross_speed=gross_speed,
                                    fine_speed=fine_speed, payload_knowledge=payload_knowledge,
                                    payload_error=payload_error),
        speeds=_speeds(speeds), jobs=jobs, model_error_samples=model_error_samples, scheduler=scheduler,
    )
    _note_aliases(controllers)
    if connect_url is not None:
        check_viewer_url(connect_url)

    def record(outcome) -> Path | None:
        runs = outcome.run_results
        return record_sweep(runs, sweeps.logs(outcome.directory, runs), outcome.directory / RECORDING_FILE,
                            spawn=spawn, connect_url=connect_url, warn=_warn)

    with _ProgressBar("sweep") as bar:
        outcome, report, recording = sweeps.execute_sweep(request, out_dir, progress=bar,
                                                          record=None if no_record else record, warn=_warn)
    click.echo(f"{outcome.ran} runs done, {outcome.skipped} already saved, in {outcome.directory}")
    click.echo(format_table(throughput_rows(report)))
    click.echo(f"reports: {outcome.directory / 'report.md'}")
    if outcome.samples is not None:
        from csm_pipeline.reports.monte_carlo import statistics

        click.echo(f"\nover {len(outcome.samples)} seeded worlds (95th percentile: nearest rank; - : fails on more than 5 %):")
        click.echo(format_table(monte_carlo_rows(statistics(outcome.samples))))
        click.echo(f"statistics: {outcome.directory / 'monte_carlo.md'}")
    if not no_record:
        click.echo(f"recording: {recording}")


@cli.command()
@click.argument("directory", type=click.Path(file_okay=False, path_type=Path))
def report(directory: Path) -> None:
    """Regenerate report.md, report.json, metrics.csv and cycle_time_vs_precision.png of a run or sweep
    DIRECTORY from its saved results."""
    from csm_pipeline.reports.directory import report_directory

    summary, paths = report_directory(directory)
    click.echo(format_table(throughput_rows(summary)))
    click.echo("wrote " + ", ".join(str(p) for p in paths))


@cli.command()
@click.argument("task")
@click.option("--precision", "precision_mm", type=float, required=True, metavar="MM",
              help="Required fine-move precision: max tool-point tracking error over the fine moves, mm.")
@click.option("--controller", "controllers", default="all", show_default=True, metavar="NAME[,NAME...]",
              help=_CONTROLLER_HELP)
@click.option("--max-speed", type=float, default=4.0, show_default=True, help="The fastest speed factor tried.")
@click.option("--levels", type=int, default=None, help="Table levels per dimension [default: as for run].")
@click.option("--lookup", type=click.Choice(["nearest", "multilinear"]), default="multilinear", show_default=True,
              help="csm's and stanford's lookup in the run's table.")
@click.option("--bandwidth", "bandwidths", multiple=True, default=("max", "0.5max", "20"), show_default=True,
              metavar="W|W1,...,Wn|max|Fmax",
              help="A candidate servo bandwidth (as for run; repeat the option for several, the first is bracketed "
                   "first): each controller is tuned over them, a fixed value taken at most at max (csm-1978 keeps "
                   "the paper's 20 rad/s).")
@click.option("--drive-feedforward", default="friction,transmission", show_default=True,
              metavar="TERM[,TERM...]|none", help="As for run.")
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="Local worker processes [default: cores; not with --scheduler].")
@click.option("--out", "out_dir", type=str, default=None, callback=_out_directory,
              help="Tune directory; name an existing one to resume it [default: a new runs/<task>-tune-<timestamp>/].")
@click.option("--json", "as_json", is_flag=True, help="Print tune.json instead of a table.")
@_world_options
@_cluster_options
@_payload_options
def tune(task, precision_mm, controllers, max_speed, levels, lookup, bandwidths, drive_feedforward, jobs, out_dir,
         as_json, world, model_error, friction_error, seed, scheduler, model_error_samples, payload_knowledge,
         payload_error) -> None:
    """For each controller, the gross and fine speed factors of the shortest cycle of TASK that passes with
    the fine moves within --precision; resumable, verified by a fresh run. With --model-error-samples K each
    point runs on K seeded worlds and is judged by its 95th percentile: it must pass within --precision on at
    least 95 % of them, and the cycle time compared is the 95th percentile.

    Writes tune.json, tune.md and tune_runs.png (every run: cycle time against fine-move error, the frontier
    per controller).
    """
    from csm_pipeline.execution.servo import BandwidthChoice
    from csm_pipeline.experiment import RunRequest
    from csm_pipeline.reports.tune import tune_rows
    from csm_pipeline.tune import TuneRequest, execute_tune

    request = TuneRequest(
        run=RunRequest.from_options(task=task, controllers=controllers, levels=levels, lookup=lookup,
                                    drive_feedforward=drive_feedforward, world=world, model_error=model_error,
                                    friction_error=friction_error, seed=seed, payload_knowledge=payload_knowledge,
                                    payload_error=payload_error),
        precision_mm=precision_mm, max_speed=max_speed, jobs=jobs, model_error_samples=model_error_samples,
        scheduler=scheduler, bandwidths=tuple(BandwidthChoice.parse(text) for text in bandwidths),
    )
    _note_aliases(controllers)
    with _ProgressBar("tune") as bar:
        outcome = execute_tune(request, out_dir, progress=bar)
    if as_json:
        click.echo(json.dumps(outcome.summary, indent=2))
        return
    click.echo(format_table(tune_rows(outcome.summary)))
    gains = outcome.summary["csm_throughput_gain"]
    if gains:
        click.echo("csm's throughput gain: " + ", ".join(f"{name} {gain:.2f}x" for name, gain in gains.items()))
    click.echo(f"{outcome.ran} runs made in {outcome.directory}; reports: {outcome.directory / 'tune.md'}")


def _speeds(text: str) -> tuple[float, ...]:
    from csm_pipeline.errors import ConfigError

    try:
        return tuple(float(item) for item in text.split(",") if item.strip())
    except ValueError:
        raise ConfigError("--speeds", "speeds", text, "must be a comma list of numbers, e.g. 0.5,1,2") from None


def throughput_rows(summary: dict) -> list[tuple[str, ...]]:
    """Best throughput of the passing runs per controller."""
    rows = [("controller", "best speed", "cycles/h", "cycle_s", "fine_max_mm")]
    for name, best in summary["best_throughput"].items():
        if best is None:
            rows.append((name, "-", "no passing run", "-", "-"))
        else:
            rows.append((name, f"{best['speed']:g}", f"{best['cycles_per_hour']:.0f}", f"{best['cycle_time_s']:.3f}",
                         f"{best['fine_max_error_mm']:.3f}"))
    return rows


def monte_carlo_rows(stats: dict) -> list[tuple[str, ...]]:
    """Per controller and speed: passes over the seeds, median and 95th percentile of cycle time and fine error."""
    def fmt(value):
        return "-" if value is None else f"{value:.3f}"

    rows = [("controller", "speed", "passed", "cycle_p50_s", "cycle_p95_s", "fine_p50_mm", "fine_p95_mm")]
    for p in stats["points"]:
        rows.append((p["controller"], f"{p['speed']:g}", f"{p['passed']}/{p['samples']}",
                     fmt(p["cycle_time_s"]["median"]), fmt(p["cycle_time_s"]["p95"]),
                     fmt(p["fine_max_error_mm"]["median"]), fmt(p["fine_max_error_mm"]["p95"])))
    return rows


@cli.group()
def table() -> None:
    """Build and inspect configuration-space tables (G, J, C_i on a grid)."""


def _table_options(command):
    options = [
        click.option("--levels", default="8", show_default=True, metavar="M[,JOINT=M...]",
                     help="Grid levels per table dimension; per-joint overrides after a comma."),
        click.option("--dtype", type=click.Choice(["float64", "float32", "float16"]), default="float64",
                     show_default=True, help="Storage dtype of the coefficients."),
        click.option("--prune", "prune", type=float, default=None, metavar="THRESH",
                     help="Drop coefficients whose largest torque contribution is below THRESH (N·m)."),
        click.option("--no-cache", is_flag=True, help="Neither read nor write the table cache."),
        click.option("--jobs", type=click.IntRange(min=1), default=None, help="Worker processes (default: cores)."),
        click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


@table.command("build")
@click.argument("robot")
@_table_options
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the table to this new .npz file (an existing file is not overwritten).")
def table_build(robot, levels, dtype, prune, no_cache, jobs, as_json, out) -> None:
    """Build ROBOT's table from Drake and save it (to the cache and/or --out)."""
    from csm_pipeline.reports.table_info import build_table_file, format_table_info

    with _ProgressBar("building table") as bar:
        info = build_table_file(robot, _table_request(levels, dtype, prune), out=out, use_cache=not no_cache,
                                jobs=jobs, progress=bar)
    click.echo(json.dumps(info, indent=2) if as_json else format_table_info(info))


@table.command("info")
@click.argument("robot_or_file")
@_table_options
def table_info(robot_or_file, levels, dtype, prune, no_cache, jobs, as_json) -> None:
    """Accounting and accuracy of ROBOT's table (cached, built if missing) or of a table FILE (.npz)."""
    from csm_pipeline.io.table_store import names_table_file
    from csm_pipeline.reports.table_info import format_table_info
    from csm_pipeline.reports.table_info import table_info as describe

    def rebuilding(exc) -> None:
        click.echo(f"warning: {exc}; rebuilding", err=True)

    if names_table_file(robot_or_file) and (levels != "8" or dtype != "float64" or prune is not None or no_cache):
        from csm_pipeline.errors import ConfigError

        raise ConfigError("table info", "options", robot_or_file,
                          "--levels, --dtype, --prune and --no-cache choose a ROBOT's table; a FILE is read as it is")

    with _ProgressBar("building table") as bar:
        info = describe(robot_or_file, _table_request(levels, dtype, prune), use_cache=not no_cache, jobs=jobs,
                        progress=bar, on_rebuild=rebuilding)
    click.echo(json.dumps(info, indent=2) if as_json else format_table_info(info))


def _table_request(levels: str, dtype: str, prune: float | None):
    from csm_pipeline.errors import ConfigError
    from csm_pipeline.table import TableRequest
    from csm_pipeline.table.build import MAX_LEVELS, MIN_LEVELS

    default, *overrides = levels.split(",")
    per_joint = {}
    try:
        for item in overrides:
            name, _, value = item.partition("=")
            per_joint[name.strip()] = int(value)
        return TableRequest(levels=int(default), per_joint_levels=per_joint or None, dtype=dtype, prune_threshold=prune)
    except ValueError:
        raise ConfigError("--levels", "levels", levels,
                          f"must be M or M,JOINT=M,... with integers M in [{MIN_LEVELS}, {MAX_LEVELS}]") from None


class _ProgressBar:
    """A terminal progress bar on stderr fed by ``(done, total, finished)`` callbacks: runs done/total, the job
    that finished last and the ETA; silent when stderr is not a terminal (logs and pipes stay clean)."""

    def __init__(self, label: str, stream=None):
        self._label = label
        self._stream = stream
        self._bar = None
        self._finished = ""

    def __enter__(self):
        return self

    def __call__(self, done: int, total: int, finished: str = "") -> None:
        stream = self._stream or sys.stderr
        if not stream.isatty():
            return
        if finished:
            self._finished = finished
        if self._bar is None:
            self._bar = click.progressbar(length=total, label=self._label, file=stream, show_pos=True,
                                          show_eta=True, item_show_func=lambda _: self._finished or None)
            self._bar.__enter__()
        self._bar.update(done - self._bar.pos)

    def __exit__(self, *exc_info) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc_info)


class _SimulationBar:
    """A terminal progress bar on stderr over a run's simulations, fed ``(simulated s done, in all)``: silent
    when stderr is not a terminal."""

    def __init__(self, stream=None):
        self._stream = stream
        self._bar = None

    def __enter__(self):
        return self

    def __call__(self, done_s: float, total_s: float) -> None:
        stream = self._stream or sys.stderr
        if not stream.isatty() or total_s <= 0:
            return
        if self._bar is None:
            self._bar = click.progressbar(length=1000, label=f"simulating {total_s:.0f} s", file=stream,
                                          show_percent=True, show_eta=True)
            self._bar.__enter__()
        self._bar.update(round(1000 * min(done_s / total_s, 1.0)) - self._bar.pos)

    def __exit__(self, *exc_info) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc_info)


def joint_limit_rows(spec) -> list[tuple[str, ...]]:
    """One row per joint; SI units (rad or m for positions, and their rates; N·m or N for efforts)."""
    rows = [("joint", "type", "lower", "upper", "vel", "acc", "jerk", "effort", "armature")]
    for j in spec.joints:
        values = (j.position_lower, j.position_upper, j.velocity_limit, j.acceleration_limit,
                  j.jerk_limit, j.effort_limit, j.armature)
        rows.append((j.name, j.kind, *(f"{v:.4g}" for v in values)))
    return rows


def plan_rows(summary: dict) -> list[tuple[str, ...]]:
    """One row per step of a plan summary (``Plan.to_dict``), in time order; times in s."""
    rows = [("step", "name", "kind", "method", "start_s", "duration_s", "bound_s", "|qd|/lim", "|qdd|/lim", "|tau|/lim")]
    items = [(s["t_start_s"], s["step"], s) for s in summary["segments"]]
    items += [(e["t_start_s"], e["step"], e) for e in summary["events"]]
    for _, _, item in sorted(items, key=lambda entry: entry[:2]):
        peaks = item.get("peaks")
        ratios = [f"{peaks[q]['ratio']:.3f} {peaks[q]['joint']}" for q in ("velocity", "acceleration", "torque")] \
            if peaks else ["-"] * 3
        bound = f"{item['bound_duration_s']:.4f}" if "bound_duration_s" in item else "-"
        rows.append((str(item["step"]), item["name"], item["kind"], item.get("method", "-"),
                     f"{item['t_start_s']:.4f}", f"{item['duration_s']:.4f}", bound, *ratios))
    return rows


def format_table(rows: list[tuple[str, ...]]) -> str:
    """Left-aligned text columns, a rule under the header row."""
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main() -> None:
    """The console script. Click's own usage errors (unknown command or option, a value of the wrong type)
    become one line too: ``error: <message> (see 'csm-pipeline [COMMAND] --help')``, exit code 2."""
    try:
        code = cli.main(prog_name="csm-pipeline", standalone_mode=False)
    except click.ClickException as exc:
        hint = exc.ctx.command_path if isinstance(exc, click.UsageError) and exc.ctx is not None else "csm-pipeline"
        click.echo(f"error: {exc.format_message()} (see '{hint} --help')", err=True)
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        click.echo("interrupted", err=True)
        sys.exit(INTERRUPTED_EXIT)
    sys.exit(code if isinstance(code, int) else 0)
