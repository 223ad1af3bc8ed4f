"""The ``csm-pipeline`` command line: parses options and calls one library function per command.

Every option two commands share is declared once here, its default and help taken from the constant it
describes. Errors the user can cause (:class:`~csm_pipeline.errors.CsmPipelineError`) print one line,
``error: <message>``, on stderr and exit with code 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from csm_pipeline import __version__
from csm_pipeline.errors import ConfigError, CsmPipelineError
from csm_pipeline.execution.drive_feedforward import DRIVE_TERMS
from csm_pipeline.execution.payload_knowledge import ERROR_RANGE, PAYLOAD_KNOWLEDGE
from csm_pipeline.execution.servo import PAPER_BANDWIDTH_RAD_S
from csm_pipeline.study.cluster import CONNECT_TIMEOUT_S, WORKER_WAIT_S
from csm_pipeline.study.requests import (
    ALL_CONTROLLERS,
    DEFAULT_MAX_SPEED,
    DEFAULT_SPEEDS,
    LEARNING_CONTROLLERS,
    LEARNING_ERRORS,
    MAX_CYCLES,
    TORQUE_MODELS,
    TUNE_BANDWIDTHS,
    RunRequest,
    alias_notes,
)
from csm_pipeline.table import LOOKUP_MODES, STORAGE_DTYPES
from csm_pipeline.table.design import DEFAULT_CELL_BUDGET
from csm_pipeline.world import DEFAULT_MODEL_ERROR, WORLD_PROFILES
from csm_pipeline.world.model_error import DEFAULT_FRICTION_ERROR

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


def _options(*options):
    """One decorator applying several click options, in the order given (as they show in --help)."""

    def apply(command):
        for option in reversed(options):
            command = option(command)
        return command

    return apply


def _out_directory(ctx, param, value: str | None) -> Path | None:
    """--out names a directory; '' (what a shell passes for an unset variable) is refused, not taken as the
    current directory (``--out .`` says that)."""
    if value is None:
        return None
    if not value.strip():
        raise click.BadParameter("'' names no directory (use --out . for the current one)", ctx=ctx, param=param)
    return Path(value)


def _speed_list(ctx, param, text: str) -> tuple[float, ...]:
    try:
        return tuple(float(item) for item in text.split(",") if item.strip())
    except ValueError:
        raise ConfigError("--speeds", "speeds", text, "must be a comma list of numbers, e.g. 0.5,1,2") from None


# The options of more than one command, each declared once.
_json = click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON instead of a table.")
_speed = click.option(
    "--speed",
    type=float,
    default=1.0,
    show_default=True,
    help="Speed factor s: velocity limits x s, acceleration x s^2, jerk x s^3; torque limits never scale.",
)
_split_speeds = _options(
    click.option(
        "--gross-speed",
        type=float,
        default=None,
        help="Speed factor of the gross moves [default: --speed; in a sweep, the swept speed].",
    ),
    click.option(
        "--fine-speed",
        type=float,
        default=None,
        help="Speed factor of the fine moves [default: --speed; in a sweep, the swept speed].",
    ),
)
_torque_model = click.option(
    "--torque-model",
    type=click.Choice(TORQUE_MODELS),
    default=TORQUE_MODELS[0],
    show_default=True,
    help="The planner's torque constraint: Drake's exact inverse dynamics, or the configuration-space table "
    "(multilinear lookup; levels as for run).",
)
_controllers = click.option(
    "--controller",
    "controllers",
    default="all",
    show_default=True,
    metavar="NAME[,NAME...]",
    help=f"{', '.join(ALL_CONTROLLERS)}, or all (these), and the learning {', '.join(LEARNING_CONTROLLERS)} (the "
    "base law plus a feedforward learned from cycle to cycle; see --cycles). csm-1978 is the paper's design (its "
    f"table M = 8, nearest, 16 bit, and its {PAPER_BANDWIDTH_RAD_S:g} rad/s servo); pd-max is pd at max.",
)
_cycles = click.option(
    "--cycles",
    type=int,
    default=RunRequest.cycles,
    show_default=True,
    metavar="N",
    help=f"Run the cycle N times in one world (1 <= N <= {MAX_CYCLES}): a learning controller "
    f"({', '.join(LEARNING_CONTROLLERS)}) carries its correction from each cycle to the next, and its figures are "
    "its last cycle's (report.md: every cycle's); any other controller is simulated once, its cycles in one world "
    "being all the same. N > 1 needs a learning controller.",
)
_learn_from = click.option(
    "--learn-from",
    type=click.Choice(LEARNING_ERRORS),
    default=RunRequest.learn_from,
    show_default=True,
    help="What a learning controller learns from: the link's error estimated from the encoders and its own torque "
    "on the datasheet's drive (Q's corner per move, an 8-tick phase lead), or the motor encoders' error (Q's corner "
    "per joint). The link estimate learns more on both shipped arms: docs/learning.md.",
)
_learning = _options(_cycles, _learn_from)
_table_choice = _options(
    click.option(
        "--levels",
        type=int,
        default=None,
        help="Table levels per dimension, over every joint the coefficients depend on [default: the most within "
        "--table-cells, over the joints worth their resolution: 16 over 4 on both shipped arms].",
    ),
    click.option(
        "--table-cells",
        type=int,
        default=None,
        help="The default table's cell budget: its design takes the most levels within it over the joints worth "
        "their resolution (279841 = 23 over 4, the finest 4-D table the build allows on the Stanford arm) "
        f"[default: {DEFAULT_CELL_BUDGET:,}].",
    ),
    click.option(
        "--lookup",
        type=click.Choice(LOOKUP_MODES),
        default="multilinear",
        show_default=True,
        help="csm's and stanford's lookup in the run's table (csm-1978 always reads the paper's table nearest).",
    ),
)
_drive_feedforward = click.option(
    "--drive-feedforward",
    default=",".join(DRIVE_TERMS),
    show_default=True,
    metavar="TERM[,TERM...]|none",
    help="Realistic world: what csm and computed-torque add from the datasheet's drives: friction (b v_d + tau_c "
    "tanh(v_d / v_s)), transmission (the motor setpoint ahead of the link by K^-1 tau_model), or none.",
)
_BANDWIDTH_HELP = (
    "W rad/s for every joint, one per joint, or max: per joint the highest its own sampled loop allows "
    f"with a 3 dB gain margin (Fmax: a fraction of it, e.g. 0.5max; {PAPER_BANDWIDTH_RAD_S:g} is the "
    f"paper's low-gain servo, which csm-1978 keeps)"
)
_servo = _options(
    click.option(
        "--bandwidth",
        default="max",
        show_default=True,
        metavar="W|W1,...,Wn|max|Fmax",
        help=f"Servo bandwidth of every controller: {_BANDWIDTH_HELP}.",
    ),
    _drive_feedforward,
)
_world = _options(
    click.option(
        "--world",
        type=click.Choice(WORLD_PROFILES),
        default=None,
        help="The simulated arm: realistic (flexible drives, friction, motor encoders, delay; the default "
        "when the robot states its drives) or ideal (rigid, exact sensing, no delay).",
    ),
    click.option(
        "--model-error",
        type=float,
        default=DEFAULT_MODEL_ERROR,
        show_default=True,
        help="Model error F: the world's link masses and inertias scaled by factors in [1-F, 1+F], centres "
        "of mass moved by up to F x the link's extent (seeded by --seed); 0 <= F < 0.5.",
    ),
    click.option(
        "--friction-error",
        type=float,
        default=DEFAULT_FRICTION_ERROR,
        show_default=True,
        help="Realistic world: its drives' Coulomb and viscous friction = the datasheet's x factors in "
        "[1-F, 1+F] (seeded; --model-error scales stiffness, damping and motor inertia likewise); "
        "0 <= F < 1.",
    ),
    click.option(
        "--seed",
        type=click.IntRange(min=0),
        default=0,
        show_default=True,
        help="Seed of the model-error draw (and of the encoder noise, if any).",
    ),
)
_model = click.option(
    "--model",
    default=None,
    metavar="DIR|identified",
    help="What the controllers know of the arm (table, servo max, control laws, drive feedforward, the "
    "planner's dynamics): the datasheet [default], the robot folder written by identify into DIR, or "
    "identified: the arm identified first on each run's own world (model error, friction error, seed; identify's "
    "defaults), kept in the model cache. The world is always the datasheet arm with --model-error.",
)
# What a run does, shared by run and sweep (tune chooses the speeds and the bandwidths itself).
_run_choices = _options(_split_speeds, _controllers, _learning, _table_choice, _servo, _torque_model, _world, _model)
_payload = _options(
    click.option(
        "--payload-knowledge",
        type=click.Choice(PAYLOAD_KNOWLEDGE),
        default="declared",
        show_default=True,
        help="What the controllers are told of the part at grasp: its declared inertial parameters (csm "
        "adds the table's payload terms, stanford their G and J_ii, computed-torque adds the part to "
        "its model) or nothing.",
    ),
    click.option(
        "--payload-error",
        type=float,
        default=0.0,
        show_default=True,
        help=f"Declared part mass and inertia = the true ones x (1 + F), {ERROR_RANGE[0]:g} < F < {ERROR_RANGE[1]:g}.",
    ),
)
_cluster = _options(
    click.option(
        "--jobs",
        type=click.IntRange(min=1),
        default=None,
        help="Local worker processes [default: one per core; 1: one job after another, here; not with --scheduler].",
    ),
    click.option(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Run the jobs on the workers of the running Dask scheduler at ADDRESS (e.g. "
        "tcp://scheduler-host:8786; needs the cluster extra) instead of local worker processes. An "
        f"unreachable scheduler is an error after at most {CONNECT_TIMEOUT_S:g} s, a scheduler "
        f"without workers after {WORKER_WAIT_S:g} s more. Results are the same as local ones, job "
        "for job.",
    ),
    click.option(
        "--model-error-samples",
        type=int,
        default=None,
        metavar="K",
        help="Monte Carlo over model error: every point on K seeded worlds, seeds --seed ... --seed+K-1; "
        "success rate, median and 95th percentile (nearest rank) per controller and speed.",
    ),
)
_out = click.option(
    "--out",
    "out_dir",
    type=str,
    default=None,
    callback=_out_directory,
    help="The command's directory [default: a new one under runs/]; a sweep or tune resumes in an existing one.",
)
_recording = _options(
    click.option("--spawn", is_flag=True, help="Also open a Rerun viewer on the recording."),
    click.option(
        "--connect",
        "connect_url",
        default=None,
        metavar="URL",
        help="Also stream to a running Rerun viewer at URL (e.g. rerun+http://127.0.0.1:9876/proxy).",
    ),
    click.option("--no-record", is_flag=True, help="Do not write recording.rrd."),
)
_table_build = _options(
    click.option(
        "--levels",
        default=None,
        metavar="M[,JOINT=M...]",
        help="Grid levels per table dimension, over every joint the coefficients depend on; per-joint overrides "
        "after a comma [default: the table a run uses, the most levels within --table-cells over the joints worth "
        "their resolution].",
    ),
    click.option(
        "--table-cells",
        type=int,
        default=None,
        help=f"The default table's cell budget, as for run [default: {DEFAULT_CELL_BUDGET:,}].",
    ),
    click.option(
        "--dtype",
        type=click.Choice(STORAGE_DTYPES),
        default=STORAGE_DTYPES[0],
        show_default=True,
        help="Storage dtype of the coefficients.",
    ),
    click.option(
        "--prune",
        "prune",
        type=float,
        default=None,
        metavar="THRESH",
        help="Drop coefficients whose largest torque contribution is below THRESH (N·m).",
    ),
    click.option("--no-cache", is_flag=True, help="Neither read nor write the table cache."),
    click.option("--jobs", type=click.IntRange(min=1), default=None, help="Worker processes [default: cores]."),
    _json,
)


def _warn(message: str) -> None:
    click.echo(f"warning: {message}", err=True)


def _say(message: str) -> None:
    """Progress notes, on stderr and only for a person at a terminal (logs and pipes stay clean)."""
    if sys.stderr.isatty():
        click.echo(message, err=True)


def _note_aliases(controllers: str) -> None:
    for line in alias_notes(controllers):
        click.echo(f"note: {line}", err=True)


def _run_request(**options) -> RunRequest:
    """The request of ``run``, ``sweep`` or ``tune`` from the options it shares with them (an old controller name
    noted)."""
    request = RunRequest.from_options(**options)
    _note_aliases(options["controllers"])
    return request


def _check_viewer(connect_url: str | None) -> None:
    if connect_url is not None:
        from csm_pipeline.recording import check_viewer_url

        check_viewer_url(connect_url)


@cli.command()
@click.argument("robot", nargs=-1)
@_json
def robots(robot: tuple[str, ...], as_json: bool) -> None:
    """List robots: name, DOF, joint types, source.

    With no ROBOT, the shipped ones. Each ROBOT is a shipped name or a path to a robot.yaml, .urdf or .sdf
    file; given robots also get their joint limits table.
    """
    from csm_pipeline.reports.rows import format_table, joint_limit_rows, robot_rows
    from csm_pipeline.robots import load_robot, shipped_robot_names

    specs = [load_robot(name).spec for name in (robot or shipped_robot_names())]
    if as_json:
        click.echo(json.dumps([spec.to_dict() for spec in specs], indent=2))
        return
    click.echo(format_table(robot_rows(specs)))
    for spec in specs if robot else ():
        click.echo(
            f"\n{spec.title} ({spec.name}): tool frame {spec.tool_frame!r}, gravity {list(spec.gravity_mps2)} m/s^2"
        )
        click.echo(format_table(joint_limit_rows(spec)))


@cli.command()
@_json
def tasks(as_json: bool) -> None:
    """List the shipped tasks: name (the file stem), robot, steps, title."""
    from csm_pipeline.reports.rows import format_table, task_rows
    from csm_pipeline.tasks import load_task, shipped_task_names

    summaries = [load_task(name).to_dict() for name in shipped_task_names()]
    click.echo(json.dumps(summaries, indent=2) if as_json else format_table(task_rows(summaries)))


@cli.command()
@click.argument("task")
@_speed
@_split_speeds
@_torque_model
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON (q sampled at 100 Hz).")
def plan(task: str, speed: float, gross_speed, fine_speed, torque_model: str, as_json: bool) -> None:
    """Time TASK (a shipped task name or a task .yaml path): gross moves by TOPP-RA, fine moves by Ruckig.

    Both kinds are torque-limited, and every sample at 1 kHz is verified within the position, velocity,
    acceleration and torque limits. The table gives, per step, the peak |value| / limit and the joint where
    it occurs.
    """
    from csm_pipeline.reports.rows import PLAN_BOUND_NOTE, format_table, plan_rows, plan_title
    from csm_pipeline.study.setup import plan_with

    summary = plan_with(task, speed, torque_model, gross_speed=gross_speed, fine_speed=fine_speed).to_dict()
    if as_json:
        click.echo(json.dumps(summary))
        return
    click.echo(plan_title(summary))
    click.echo(format_table(plan_rows(summary)))
    click.echo(PLAN_BOUND_NOTE)


@cli.command()
@click.argument("task")
@_speed
@_run_choices
@click.option(
    "--encoder-noise", type=float, default=0.0, show_default=True, help="Ideal world: encoder noise std, rad (m)."
)
@click.option(
    "--encoder-resolution",
    type=float,
    default=0.0,
    show_default=True,
    help="Ideal world: encoder quantisation step, rad (m); 0 = exact.",
)
@_payload
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes the controllers' simulations share [default: cores; 1: one after another here].",
)
@click.option(
    "--resolution",
    type=int,
    default=1,
    show_default=True,
    help="Worlds each controller runs on, 1 to 21: this one and K - 1 whose motors' Coulomb friction differs from "
    "it by +-1e-6, +-2e-6, ... (physically nothing, enough to move a settle decision); prints each controller's "
    "range of cycle time and fine-move error over the runs that passed, and the verdict names the controllers "
    "within it. Realistic world.",
)
@click.option("--no-cache", is_flag=True, help="Neither read nor write the table and plan caches.")
@_out
@_recording
def run(task, jobs, no_cache, out_dir, spawn, connect_url, no_record, **options) -> None:
    """Plan TASK at --speed and execute it in Drake under each controller; write results.json.

    Prints, per controller: success, cycle time (motion + settle waits + dwells), fine-move tracking error
    (max, RMS) and place error of the tool point in mm, peak |τ|/limit and the fraction of saturated ticks.
    """
    from csm_pipeline.reports.directory import report_directory
    from csm_pipeline.reports.rows import format_table
    from csm_pipeline.reports.run_table import LEGEND, cycle_lines, resolution_lines, run_rows, run_verdict
    from csm_pipeline.study.run import execute_run

    request = _run_request(task=task, use_cache=not no_cache, **options)
    _check_viewer(connect_url)

    def finish(outcome, run_dir: Path) -> Path | None:
        report_directory(run_dir, [outcome.result])
        if no_record:
            return None
        from csm_pipeline.recording import RECORDING_FILE, record_run  # Rerun (and pyarrow): only to record

        return record_run(outcome, run_dir / RECORDING_FILE, spawn=spawn, connect_url=connect_url, warn=_warn)

    with _ProgressBar("simulating", simulated=True) as simulated:
        outcome, run_dir, recording = execute_run(
            request, out_dir, progress=_say, jobs=jobs, warn=_warn, simulated=simulated, finish=finish
        )
    click.echo(format_table(run_rows(outcome.result)))
    for line in (*cycle_lines(outcome.result), *resolution_lines(outcome.result)):
        click.echo(line)
    click.echo(LEGEND)
    click.echo(run_verdict(outcome.result))
    click.echo(f"results: {run_dir / 'results.json'}; reports: {run_dir / 'report.md'}")
    if not no_record:
        click.echo(f"recording: {recording}")


@cli.command()
@click.argument("task")
@click.option(
    "--speeds",
    default=",".join(f"{s:g}" for s in DEFAULT_SPEEDS),
    show_default=True,
    metavar="S[,S...]",
    callback=_speed_list,
    help="Speed factors.",
)
@_run_choices
@_payload
@_cluster
@_out
@_recording
def sweep(
    task, speeds, jobs, scheduler, model_error_samples, out_dir, spawn, connect_url, no_record, **options
) -> None:
    """Run TASK at each speed under each controller in parallel; resumable; throughput reports.

    Each (speed, controller) result is saved as it finishes; re-running the same command with the same --out
    skips the finished ones. With --model-error-samples K every point runs on K seeded worlds and
    monte_carlo.md gives the statistics over them (report.md and the recording: the first seed's world).
    """
    from csm_pipeline.io.sweep_store import logs
    from csm_pipeline.reports.directory import report_directory
    from csm_pipeline.reports.rows import format_table, monte_carlo_rows, throughput_rows
    from csm_pipeline.study.requests import SweepRequest
    from csm_pipeline.study.statistics import statistics
    from csm_pipeline.study.sweep import execute_sweep

    run_request = _run_request(task=task, **options)
    request = SweepRequest(
        run=run_request, speeds=speeds, jobs=jobs, model_error_samples=model_error_samples, scheduler=scheduler
    )
    _check_viewer(connect_url)

    def finish(outcome) -> tuple[dict, Path | None]:
        summary, _ = report_directory(outcome.directory, outcome.run_results, outcome.samples)
        if no_record:
            return summary, None
        from csm_pipeline.recording import RECORDING_FILE, record_sweep

        runs = outcome.run_results
        return summary, record_sweep(
            runs,
            logs(outcome.directory, runs),
            outcome.directory / RECORDING_FILE,
            spawn=spawn,
            connect_url=connect_url,
            warn=_warn,
        )

    with _ProgressBar("sweep") as bar:
        outcome, (summary, recording) = execute_sweep(
            request, out_dir, progress=bar, warn=_warn, say=_say, finish=finish
        )
    click.echo(f"{outcome.ran} runs done, {outcome.skipped} already saved, in {outcome.directory}")
    click.echo(format_table(throughput_rows(summary)))
    click.echo(f"reports: {outcome.directory / 'report.md'}")
    if outcome.samples is not None:
        click.echo(
            f"\nover {len(outcome.samples)} seeded worlds (95th percentile: nearest rank; - : fails on more than 5 %):"
        )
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
    from csm_pipeline.reports.rows import format_table, throughput_rows

    summary, paths = report_directory(directory)
    click.echo(format_table(throughput_rows(summary)))
    click.echo("wrote " + ", ".join(str(p) for p in paths))


@cli.command()
@click.argument("task")
@click.option(
    "--precision",
    "precision_mm",
    type=float,
    required=True,
    metavar="MM",
    help="Required fine-move precision: max tool-point tracking error over the fine moves, mm.",
)
@click.option(
    "--max-speed", type=float, default=DEFAULT_MAX_SPEED, show_default=True, help="The fastest speed factor tried."
)
@_controllers
@_learning
@_table_choice
@click.option(
    "--bandwidth",
    "bandwidths",
    multiple=True,
    default=tuple(b.text for b in TUNE_BANDWIDTHS),
    show_default=True,
    metavar="W|W1,...,Wn|max|Fmax",
    help=f"A candidate servo bandwidth, {_BANDWIDTH_HELP}; repeat the option for several, the first is "
    "bracketed first. Each controller is tuned over them, a fixed value taken at most at max.",
)
@_drive_feedforward
@_world
@_model
@_payload
@_cluster
@_out
@click.option("--json", "as_json", is_flag=True, help="Print tune.json instead of a table.")
def tune(
    task, precision_mm, max_speed, bandwidths, jobs, scheduler, model_error_samples, out_dir, as_json, **options
) -> None:
    """For each controller, the gross and fine speed factors of the shortest cycle of TASK that passes with
    the fine moves within --precision; resumable, verified by a fresh run. With --model-error-samples K each
    point runs on K seeded worlds and is judged by its 95th percentile: it must pass within --precision on at
    least 95 % of them, and the cycle time compared is the 95th percentile.

    Writes tune.json, tune.md and tune_runs.png (every run: cycle time against fine-move error, the frontier
    per controller).
    """
    from csm_pipeline.execution.servo import BandwidthChoice
    from csm_pipeline.reports.files import write_tune_reports
    from csm_pipeline.reports.rows import format_table
    from csm_pipeline.reports.tune import throughput_gain_line, tune_rows
    from csm_pipeline.study.requests import TuneRequest
    from csm_pipeline.study.tune import execute_tune

    run_request = _run_request(task=task, **options)
    request = TuneRequest(
        run=run_request,
        precision_mm=precision_mm,
        max_speed=max_speed,
        jobs=jobs,
        model_error_samples=model_error_samples,
        scheduler=scheduler,
        bandwidths=tuple(BandwidthChoice.parse(text) for text in bandwidths),
    )
    with _ProgressBar("tune") as bar:
        outcome = execute_tune(
            request,
            out_dir,
            progress=bar,
            say=_say,
            finish=lambda done: write_tune_reports(done.directory, done.summary),
        )
    if as_json:
        click.echo(json.dumps(outcome.summary, indent=2))
        return
    click.echo(format_table(tune_rows(outcome.summary)))
    gains = throughput_gain_line(outcome.summary)
    if gains:
        click.echo(gains)
    click.echo(f"{outcome.ran} runs made in {outcome.directory}; reports: {outcome.directory / 'tune.md'}")


@cli.group()
def table() -> None:
    """Build and inspect configuration-space tables (G, J, C_i on a grid)."""


@table.command("build")
@click.argument("robot")
@_table_build
@_model
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the table to this new .npz file (an existing file is not overwritten).",
)
def table_build(robot, levels, table_cells, dtype, prune, no_cache, jobs, as_json, model, out) -> None:
    """Build ROBOT's table (--model DIR: that model's of ROBOT) from Drake and save it (to the cache and/or
    --out)."""
    from csm_pipeline.reports.table_info import TableChoice, build_table_file, format_table_info
    from csm_pipeline.study.models import table_robot

    with _ProgressBar("building table") as bar:
        info = build_table_file(
            table_robot(robot, model),
            TableChoice(levels, dtype, prune, table_cells),
            out=out,
            use_cache=not no_cache,
            jobs=jobs,
            progress=bar,
        )
    click.echo(json.dumps(info, indent=2) if as_json else format_table_info(info))


@table.command("info")
@click.argument("robot_or_file")
@_table_build
@_model
def table_info(robot_or_file, levels, table_cells, dtype, prune, no_cache, jobs, as_json, model) -> None:
    """Accounting and accuracy of ROBOT's table (--model DIR: that model's of ROBOT; cached, built if missing)
    or of a table FILE (.npz)."""
    from csm_pipeline.io.table_store import names_table_file
    from csm_pipeline.reports.table_info import TableChoice, format_table_info
    from csm_pipeline.reports.table_info import table_info as describe
    from csm_pipeline.study.models import table_robot

    def rebuilding(exc) -> None:
        click.echo(f"warning: {exc}; rebuilding", err=True)

    chosen = any(
        (levels is not None, table_cells is not None, dtype != STORAGE_DTYPES[0], prune is not None, no_cache, model)
    )
    if names_table_file(robot_or_file) and chosen:
        raise ConfigError(
            "table info",
            "options",
            robot_or_file,
            "--levels, --table-cells, --dtype, --prune, --no-cache and --model choose a ROBOT's table; a FILE is read "
            "as it is",
        )
    with _ProgressBar("building table") as bar:
        info = describe(
            robot_or_file if names_table_file(robot_or_file) else table_robot(robot_or_file, model),
            TableChoice(levels, dtype, prune, table_cells),
            use_cache=not no_cache,
            jobs=jobs,
            progress=bar,
            on_rebuild=rebuilding,
        )
    click.echo(json.dumps(info, indent=2) if as_json else format_table_info(info))


@cli.command()
@click.argument("robot")
@_world
@_out
@_json
def identify(robot: str, out_dir: Path | None, as_json: bool, **options) -> None:
    """Identify ROBOT from its own motion: an optimised periodic excitation under pd at max in the chosen world,
    base parameters by weighted least squares from the motor encoders and the commanded torques, and a physically
    consistent model written as a robot folder (robot/robot.yaml) that loads like a shipped robot.

    Writes identify.json, identify.md, identify_torque.png (measured against predicted torque on a trajectory not
    used for fitting) and robot/."""
    from csm_pipeline.identification import IdentifyRequest, identify_robot
    from csm_pipeline.reports.identification import identify_documents

    outcome = identify_robot(IdentifyRequest(robot, **options), out_dir, documents=identify_documents, progress=_say)
    summary = outcome.summary
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    errors = summary["validation_error"]
    click.echo(
        f"{summary['robot']} on the {summary['world']['profile']} world: {len(summary['base_parameters'])} base "
        f"parameters, excitation condition number {summary['excitation']['condition_number']:.3g}"
    )
    click.echo(
        f"validation torque error (relative RMS over joints): datasheet {errors['datasheet']['over_joints']:.2%}, "
        f"identified {errors['consistent']['over_joints']:.2%} ({summary['error_ratio']:.3f} x)"
    )
    click.echo(
        f"identified robot: {summary['robot_description']}; report: {outcome.out_dir / 'identify.md'}; "
        f"run time {summary['run_time_s']:.0f} s"
    )


class _ProgressBar:
    """A terminal progress bar on stderr, silent when stderr is not a terminal (logs and pipes stay clean). Fed
    ``(done, total, finished)`` (jobs: the count, the job that finished last and the ETA) or, with
    ``simulated``, ``(simulated s done, in all)`` (a run's simulations: the share done and the ETA)."""

    STEPS = 1000  # the resolution of a share

    def __init__(self, label: str, stream=None, simulated: bool = False):
        self._label = label
        self._stream = stream
        self._simulated = simulated
        self._bar = None
        self._finished = ""

    def __enter__(self):
        return self

    def __call__(self, done, total, finished: str = "") -> None:
        stream = self._stream or sys.stderr
        if not stream.isatty() or total <= 0:
            return
        if finished:
            self._finished = finished
        if self._bar is None:
            if self._simulated:
                self._bar = click.progressbar(
                    length=self.STEPS,
                    label=f"{self._label} {total:.0f} s",
                    file=stream,
                    show_percent=True,
                    show_eta=True,
                )
            else:
                self._bar = click.progressbar(
                    length=total,
                    label=self._label,
                    file=stream,
                    show_pos=True,
                    show_eta=True,
                    item_show_func=lambda _: self._finished or None,
                )
            self._bar.__enter__()
        position = round(self.STEPS * min(done / total, 1.0)) if self._simulated else done
        self._bar.update(position - self._bar.pos)

    def __exit__(self, *exc_info) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc_info)


def main() -> None:
    """The console script (and ``python -m csm_pipeline``). Click's own usage errors (unknown command or
    option, a value of the wrong type) become one line too: ``error: <message> (see 'csm-pipeline [COMMAND]
    --help')``, exit code 2."""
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
