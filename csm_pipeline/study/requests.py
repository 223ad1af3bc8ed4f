"""What the commands are asked to do: :class:`RunRequest` (``run``; ``sweep`` and ``tune`` hold one), validated
before anything runs, and the controllers' names."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.control_laws import (
    CONTROLLER_NAMES,
    CSM_1978,
)
from csm_pipeline.execution.drive_feedforward import DRIVE_TERMS, check_drive_terms
from csm_pipeline.execution.encoder import Encoder
from csm_pipeline.execution.payload_knowledge import PayloadKnowledge
from csm_pipeline.execution.servo import (
    DEFAULT_DAMPING,
    PAPER_BANDWIDTH_RAD_S,
    BandwidthChoice,
)
from csm_pipeline.planning.limits import MAX_SPEED, MIN_SPEED, check_speed
from csm_pipeline.robots import Robot
from csm_pipeline.study.search import DEFAULT_MAX_SPEED, LOWEST_SPEED
from csm_pipeline.table import LOOKUP_MODES, checked_cell_budget
from csm_pipeline.table.build import MAX_LEVELS, MIN_LEVELS
from csm_pipeline.world import DEFAULT_MODEL_ERROR, WORLD_PROFILES, WorldConfig
from csm_pipeline.world.model_error import DEFAULT_FRICTION_ERROR

PD_MAX = "pd-max"  # the old name of pd at max


ALIASES = {PD_MAX: "pd"}


ALIAS_NOTE = "pd-max is pd at --bandwidth max, now the default for every controller"


ALL_CONTROLLERS = CONTROLLER_NAMES  # ``all``: the laws without learning
LEARNING_SUFFIX = "+ilc"  # a base law plus the feedforward correction it learns from cycle to cycle
LEARNING_CONTROLLERS = ("csm+ilc", "computed-torque+ilc")  # named explicitly, never part of ``all``
KNOWN_CONTROLLERS = (*ALL_CONTROLLERS, *LEARNING_CONTROLLERS)
LEARNING_TERM = "learned correction"
LEARNING_ERRORS = ("motor", "link-estimate")  # what a learning controller learns from (LearningConfig.error_source)
MAX_CYCLES = 1000
MAX_RESOLUTION = 21  # worlds per controller of a run's --resolution
SCHEDULED = ("stanford",)  # gains scheduled by J_ii(θ) / J_ii(home): its own loop, its own max
DRIVE_AWARE = ("csm", "computed-torque")  # the laws that add the drive feedforward (the paper's Eq. 1 has none)
PAYLOAD_AWARE = ("csm", "stanford", "computed-torque")  # the laws that use a declared part


TORQUE_MODELS = ("exact", "table")


def is_learning(name: str) -> bool:
    """Whether controller ``name`` learns a feedforward correction from cycle to cycle."""
    return name in LEARNING_CONTROLLERS


def base_controller(name: str) -> str:
    """The law a controller runs: a learning controller's without its suffix, any other's its own name."""
    return name.removesuffix(LEARNING_SUFFIX) if is_learning(name) else name


IDENTIFIED = "identified"  # --model: identify the arm on each run's own world first


# Fields added after sweep and tune directories were first saved: at these defaults, not part of their identity.
LATER_DEFAULTS = {"cycles": 1, "learn_from": "motor", "model": None, "table_cells": None, "resolution": 1}


@dataclass(frozen=True)
class RunRequest:
    """What ``run`` does. ``bandwidth`` and ``damping`` set the one servo gain rule for all (csm-1978 keeps the
    paper's bandwidth); ``drive_feedforward``: the drive terms csm and computed torque add in the realistic world."""

    task: str
    speed: float = 1.0
    gross_speed: float | None = None  # the gross moves' speed factor; None: ``speed``
    fine_speed: float | None = None  # the fine moves' speed factor; None: ``speed``
    controllers: tuple[str, ...] = ALL_CONTROLLERS
    levels: int | None = None  # None: the cell-budget default (see table_request)
    lookup: str = "multilinear"  # csm's and stanford's lookup in the run's table (csm-1978 always nearest)
    bandwidth: BandwidthChoice = BandwidthChoice()  # max
    damping: float = DEFAULT_DAMPING
    period_s: float = 1e-3
    seed: int = 0  # the model-error draw and the encoder noise
    world: str | None = None  # ideal | realistic; None: realistic if the robot states its drives, else ideal
    model_error: float = DEFAULT_MODEL_ERROR
    friction_error: float = DEFAULT_FRICTION_ERROR  # the realistic world's friction against the datasheet's
    drive_feedforward: tuple[str, ...] = DRIVE_TERMS
    encoder_noise: float = 0.0
    encoder_resolution: float = 0.0
    torque_model: str = "exact"  # the planner's torque constraint: Drake's exact dynamics, or the table
    use_cache: bool = True
    payload_knowledge: str = "declared"  # what the controllers are told of the part at grasp: none | declared
    payload_error: float = 0.0  # the declared mass and inertia are the part's × (1 + payload_error)
    fine_entry_tolerance_mm: float | None = None  # at most this settle tolerance before a fine move (None: the task's)
    cycles: int = 1  # the cycle run this many times in one world; a learning controller learns from each
    learn_from: str = "link-estimate"  # a learning controller's error: the link's estimate or the motor encoders'
    model: str | None = None  # the controllers' model: None the datasheet, an identify folder, or IDENTIFIED
    table_cells: int | None = None  # the default table design's cell budget (None: DEFAULT_CELL_BUDGET)
    resolution: int = 1  # worlds per controller: this one and the others of resolution_changes (a run's spread)

    @classmethod
    def from_options(
        cls,
        *,
        controllers: str,
        levels: int | None,
        bandwidth: str | None = None,
        drive_feedforward: str | None = None,
        **options,
    ) -> RunRequest:
        """From CLI options: ``controllers`` is ``all`` or a comma list (``pd-max`` read as ``pd``);
        ``bandwidth`` as :meth:`BandwidthChoice.parse` reads it; ``drive_feedforward`` a comma list or ``none``;
        None means the default."""
        names = ALL_CONTROLLERS if controllers.strip() == "all" else controller_names(controllers)
        chosen = {} if bandwidth is None else {"bandwidth": BandwidthChoice.parse(bandwidth)}
        if drive_feedforward is not None:
            words = tuple(t.strip() for t in drive_feedforward.split(",") if t.strip())
            chosen["drive_feedforward"] = () if words == ("none",) else words
        return cls(controllers=names, levels=levels, **chosen, **options).validated()

    def for_robot(self, robot: Robot) -> RunRequest:
        """The request with its world profile set for ``robot`` (:meth:`world_config`), checked against it."""
        self.bandwidth.resolve(np.ones(robot.spec.num_joints), robot.spec.num_joints)  # one value or one per joint
        profile = self.world_config(robot).profile
        learning = [c for c in self.controllers if is_learning(c)]
        if learning and profile != "realistic":
            raise ConfigError(
                "run",
                "controller",
                learning[0],
                "learns on the realistic world only (its update is designed on that world's drive loop)",
            )
        if self.resolution > 1 and profile != "realistic":
            raise ConfigError(
                "run",
                "--resolution",
                self.resolution,
                "changes the realistic world's motor friction by millionths: run it on the realistic world "
                "(the ideal world has no drives)",
            )
        return replace(self, world=profile)

    def world_config(self, robot: Robot) -> WorldConfig:
        """The world this request runs on (the default: realistic when the robot states its drives)."""
        profile = self.world or ("realistic" if robot.spec.drive is not None else "ideal")
        if profile == "realistic" and (self.encoder_noise or self.encoder_resolution):
            raise ConfigError(
                "--encoder-noise/--encoder-resolution",
                "encoder",
                (self.encoder_noise, self.encoder_resolution),
                "apply to the ideal world only; the realistic world's encoders are the robot's drive "
                "section (encoder_counts_per_rev): use --world ideal",
            )
        return WorldConfig(
            profile=profile, model_error=self.model_error, seed=self.seed, friction_error=self.friction_error
        ).validated(robot)

    def encoder(self, n: int) -> Encoder | None:
        if self.encoder_noise == 0.0 and self.encoder_resolution == 0.0:
            return None
        return Encoder(np.full(n, self.encoder_resolution), np.full(n, self.encoder_noise), self.seed)

    @property
    def payload(self) -> PayloadKnowledge:
        return PayloadKnowledge(self.payload_knowledge, self.payload_error)

    @property
    def speeds(self) -> tuple[float, float]:
        """(gross, fine) speed factors."""
        return (
            self.speed if self.gross_speed is None else self.gross_speed,
            self.speed if self.fine_speed is None else self.fine_speed,
        )

    def validated(self) -> RunRequest:
        check_speed(self.speed)
        for option, value in (("--gross-speed", self.gross_speed), ("--fine-speed", self.fine_speed)):
            if value is not None:
                check_speed(value, option)
        unknown = [c for c in self.controllers if c not in KNOWN_CONTROLLERS]
        if unknown or not self.controllers:
            raise ConfigError(
                "run", "controller", unknown[0] if unknown else "", f"allowed: {', '.join(KNOWN_CONTROLLERS)}, all"
            )
        if len(set(self.controllers)) != len(self.controllers):
            raise ConfigError("run", "controller", ",".join(self.controllers), "name each controller once")
        if self.lookup not in LOOKUP_MODES:
            raise ConfigError("run", "lookup", self.lookup, f"allowed: {', '.join(LOOKUP_MODES)}")
        if self.levels is not None and (
            isinstance(self.levels, bool)
            or not isinstance(self.levels, int)
            or not MIN_LEVELS <= self.levels <= MAX_LEVELS
        ):
            raise ConfigError("run", "levels", self.levels, f"must be an integer in [{MIN_LEVELS}, {MAX_LEVELS}]")
        checked_cell_budget(self.table_cells, "run", self.levels is not None)
        self.bandwidth.checked()
        check_drive_terms(self.drive_feedforward)
        for name in ("damping", "period_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError("run", name, value, "must be a finite number > 0")
        WorldConfig(self.world or WORLD_PROFILES[0], self.model_error, self.seed, self.friction_error).checked()
        self.payload.checked()
        if self.torque_model not in TORQUE_MODELS:
            raise ConfigError("run", "torque_model", self.torque_model, f"allowed: {', '.join(TORQUE_MODELS)}")
        if self.model is not None and (not isinstance(self.model, str) or not self.model.strip()):
            raise ConfigError("--model", "model", self.model, f"give a folder written by identify, or {IDENTIFIED}")
        entry = self.fine_entry_tolerance_mm
        if entry is not None and (isinstance(entry, bool) or not (np.isfinite(entry) and entry > 0)):
            raise ConfigError("run", "fine_entry_tolerance_mm", entry, "must be a number of mm > 0")
        for name in ("encoder_noise", "encoder_resolution"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError("run", name, value, "must be a finite number >= 0")
        self.checked_cycles()
        resolution = self.resolution
        if isinstance(resolution, bool) or not isinstance(resolution, int) or not 1 <= resolution <= MAX_RESOLUTION:
            raise ConfigError("run", "--resolution", resolution, f"must be an integer in [1, {MAX_RESOLUTION}]")
        return self

    def identity(self, without: tuple[str, ...]) -> dict:
        """The request's fields but ``without`` as a sweep's or tune's identity records them (tuples as lists);
        a field added since directories were first saved (:data:`LATER_DEFAULTS`) is left out at its default, so
        such a directory still resumes, and so is ``learn_from`` where no controller learns (it changes nothing)."""
        if not any(is_learning(c) for c in self.controllers):
            without = (*without, "learn_from")
        return {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in asdict(self).items()
            if k not in without and not (k in LATER_DEFAULTS and v == LATER_DEFAULTS[k])
        }

    def checked_cycles(self) -> None:
        """``cycles``: an integer in [1, MAX_CYCLES]; above 1 only with a learning controller to run them (any
        other controller's cycles in one world are one and the same)."""
        cycles = self.cycles
        if isinstance(cycles, bool) or not isinstance(cycles, int) or not 1 <= cycles <= MAX_CYCLES:
            raise ConfigError("run", "--cycles", cycles, f"must be an integer in [1, {MAX_CYCLES}]")
        if self.learn_from not in LEARNING_ERRORS:
            raise ConfigError("run", "--learn-from", self.learn_from, f"allowed: {', '.join(LEARNING_ERRORS)}")
        if cycles > 1 and not any(is_learning(c) for c in self.controllers):
            raise ConfigError(
                "run",
                "--cycles",
                cycles,
                f"repeats the cycle for a learning controller: name one ({', '.join(LEARNING_CONTROLLERS)}); "
                "any other controller's cycles in one world are all the same",
            )


def controller_names(text: str) -> tuple[str, ...]:
    """A comma list of controllers, old names read as their new ones (:data:`ALIASES`)."""
    return tuple(ALIASES.get(c.strip(), c.strip()) for c in text.split(","))


def alias_notes(text: str) -> list[str]:
    """One line per old controller name in ``text``, saying what it now means."""
    return [ALIAS_NOTE] if any(c.strip() == PD_MAX for c in text.split(",")) else []


DEFAULT_SPEEDS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)


MAX_SAMPLES = 10_000  # model-error samples per point


def check_samples(samples: int | None, run: RunRequest, source: str) -> None:
    """``--model-error-samples``: None, or an integer in [1, MAX_SAMPLES] on a world the seed changes."""
    if samples is None:
        return
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= MAX_SAMPLES:
        raise ConfigError(source, "model_error_samples", samples, f"must be an integer in [1, {MAX_SAMPLES}]")
    if samples > 1 and run.model_error == 0.0 and run.encoder_noise == 0.0:
        raise ConfigError(
            source,
            "--model-error-samples",
            samples,
            "with --model-error 0 every seed is the same world; give a model error F > 0",
        )


def check_one_world(run: RunRequest, source: str) -> None:
    """A sweep's or tune's run request keeps ``resolution`` 1: their spread is the Monte Carlo's, over seeds."""
    if run.resolution != 1:
        raise ConfigError(
            source,
            "resolution",
            run.resolution,
            "is a run's (--resolution); a sweep's or tune's spread is its Monte Carlo (--model-error-samples)",
        )


def check_scheduler(scheduler: str | None, jobs: int | None, source: str) -> None:
    if scheduler is not None and not scheduler.strip():
        raise ConfigError(source, "--scheduler", scheduler, "give the scheduler's address, e.g. tcp://host:8786")
    if scheduler is not None and jobs is not None:
        raise ConfigError(
            source,
            "--jobs",
            jobs,
            "sets local worker processes; with --scheduler the cluster's workers run the jobs: give one of the two",
        )


@dataclass(frozen=True)
class SweepRequest:
    run: RunRequest  # its ``speed`` is ignored: ``speeds`` are swept
    speeds: tuple[float, ...] = DEFAULT_SPEEDS
    jobs: int | None = None
    model_error_samples: int | None = None  # K: every point on seeds run.seed ... run.seed + K - 1
    scheduler: str | None = None  # a Dask scheduler's address; None: the local process pool

    def validated(self) -> SweepRequest:
        self.run.validated()
        check_one_world(self.run, "sweep")
        if self.run.gross_speed is not None and self.run.fine_speed is not None:
            raise ConfigError(
                "sweep",
                "--gross-speed/--fine-speed",
                (self.run.gross_speed, self.run.fine_speed),
                "give at most one: the swept speed sets the other (with both, every speed is the same run)",
            )
        if not self.speeds:
            raise ConfigError("sweep", "speeds", "", "give at least one speed")
        for speed in self.speeds:
            if not (isinstance(speed, (int, float)) and math.isfinite(speed) and MIN_SPEED <= speed <= MAX_SPEED):
                raise ConfigError(
                    "--speeds",
                    "speeds",
                    speed,
                    f"each speed factor must be a finite number in [{MIN_SPEED:g}, {MAX_SPEED:g}]",
                )
        speeds = tuple(float(s) for s in self.speeds)
        if len(set(speeds)) != len(speeds):
            raise ConfigError("sweep", "speeds", list(speeds), "each speed once")
        if self.jobs is not None and self.jobs < 1:
            raise ConfigError("sweep", "jobs", self.jobs, "must be >= 1")
        check_samples(self.model_error_samples, self.run, "sweep")
        check_scheduler(self.scheduler, self.jobs, "sweep")
        return replace(self, speeds=tuple(sorted(speeds)))

    @property
    def seeds(self) -> tuple[int, ...] | None:
        """The Monte Carlo seeds (None: one world, ``run.seed``, in the plain layout)."""
        if self.model_error_samples is None:
            return None
        return tuple(range(self.run.seed, self.run.seed + self.model_error_samples))

    def identity(self) -> dict:
        """What makes two sweeps the same (resume is only allowed onto the same); controllers as a set. Where
        the jobs run is not part of it: a sweep started on a cluster may resume locally."""
        run = self.run.identity(("speed", "use_cache"))
        run["controllers"] = sorted(run["controllers"])
        identity = {"run": run, "speeds": list(self.speeds)}
        if self.model_error_samples is not None:
            identity["model_error_samples"] = self.model_error_samples
        return identity


FINE_ENTRY_FRACTION = 0.5  # of the precision: the settle tolerance of a move a fine move follows


# the stiffest first: its best cycle bounds which grid points the others must run (gain_search)
TUNE_BANDWIDTHS = (
    BandwidthChoice(),
    BandwidthChoice(None, 0.5),
    BandwidthChoice((PAPER_BANDWIDTH_RAD_S,), None, at_most_max=True),
)


PAPER_ONLY = (BandwidthChoice((PAPER_BANDWIDTH_RAD_S,), None, at_most_max=True),)  # csm-1978's one servo


@dataclass(frozen=True)
class TuneRequest:
    run: RunRequest  # its speeds are what the search sets
    precision_mm: float
    max_speed: float = DEFAULT_MAX_SPEED
    jobs: int | None = None
    model_error_samples: int | None = None  # K: every point on seeds run.seed ... run.seed + K - 1
    scheduler: str | None = None  # a Dask scheduler's address; None: the local process pool
    bandwidths: tuple[BandwidthChoice, ...] = TUNE_BANDWIDTHS  # the gain axis (each at most max)

    def validated(self) -> TuneRequest:
        self.run.validated()
        check_one_world(self.run, "tune")
        if not self.bandwidths or len({b.text for b in self.bandwidths}) != len(self.bandwidths):
            raise ConfigError(
                "tune",
                "--bandwidth",
                ", ".join(b.text for b in self.bandwidths),
                "name at least one candidate bandwidth, each once",
            )
        for choice in self.bandwidths:
            choice.checked()
        if self.run.gross_speed is not None or self.run.fine_speed is not None:
            raise ConfigError(
                "tune",
                "--gross-speed/--fine-speed",
                (self.run.gross_speed, self.run.fine_speed),
                "tune chooses both speeds; give neither",
            )
        if isinstance(self.precision_mm, bool) or not (
            math.isfinite(self.precision_mm) and 0 < self.precision_mm <= 100
        ):
            raise ConfigError("tune", "precision", self.precision_mm, "must be a number of mm in (0, 100]")
        low = max(MIN_SPEED, LOWEST_SPEED)
        if isinstance(self.max_speed, bool) or not (
            math.isfinite(self.max_speed) and low <= self.max_speed <= MAX_SPEED
        ):
            raise ConfigError(
                "tune", "max_speed", self.max_speed, f"must be a speed factor in [{low:g}, {MAX_SPEED:g}]"
            )
        if self.jobs is not None and self.jobs < 1:
            raise ConfigError("tune", "jobs", self.jobs, "must be >= 1")
        check_samples(self.model_error_samples, self.run, "tune")
        check_scheduler(self.scheduler, self.jobs, "tune")
        return self

    def candidates(self, controller: str) -> tuple[BandwidthChoice, ...]:
        """The bandwidths ``controller`` is tuned over (csm-1978: the paper's servo alone)."""
        if controller == CSM_1978:
            return PAPER_ONLY
        return tuple(b if b.relative else replace(b, at_most_max=True) for b in self.bandwidths)

    @property
    def seeds(self) -> tuple[int | None, ...]:
        """The seeds each point runs on: (None,) for one world (``run.seed``, the plain layout)."""
        if self.model_error_samples is None:
            return (None,)
        return tuple(range(self.run.seed, self.run.seed + self.model_error_samples))

    def identity(self) -> dict:
        """What makes two tunes the same (resume is only allowed onto the same); controllers as a set."""
        run = self.run.identity(("speed", "use_cache", "controllers", "bandwidth"))  # bandwidths: the gain axis
        identity = {
            "run": run,
            "controllers": sorted(self.run.controllers),
            "precision_mm": self.precision_mm,
            "max_speed": self.max_speed,
            "bandwidths": [b.text for b in self.bandwidths],
        }
        if self.model_error_samples is not None:
            identity["model_error_samples"] = self.model_error_samples
        return identity
