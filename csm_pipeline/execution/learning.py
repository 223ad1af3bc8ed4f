"""Iterative learning control: a feedforward torque learned from one cycle for the next (Arimoto et al. 1984).

An assembly cell repeats one cycle, and what the best model leaves of its tracking error (friction at
reversals, the link's sag, the drives' deflection, the model's own error) repeats with it. On top of any
controller's torque the controller adds a correction u on the tick grid of each planned move, and after each
cycle updates it from the error its own encoders measured in that cycle:

    u_{k+1} = (1 − β_k) u_k + β_k Π Q (u_k + L e_k),

per joint and per move, where

* e_k is, by default, the motor-side error the servo itself acts on, e = θ_d + δ − θ_m (δ the transmission
  offset of the drive feedforward, θ_m the encoder reading), over the move's window (below); or
  (``error_source="link-estimate"``) the link's, e = θ_d − q̂, with q̂ estimated after the cycle from the
  encoder and the controller's own commands through the datasheet's drive (:func:`link_estimate`), above the
  servo's integral corner K_i / K_p, and the motor's below it (:func:`learned_error`): there the integral pins the
  motor to its setpoint whatever torque is added, and the link sits behind it by the deflection its own load sets,
  so the part of the link's error the datasheet's deflection misses is the setpoint's to remove, not a torque's
  (learned, it winds the correction up against the integral). Never the world's true link position: what a cell's
  controller can measure is what it learns from.
* L is the servo's own PID on the error one tick ahead (``LEAD_TICKS``, the loop's one period of computation
  delay; ``lead_ticks`` ahead for a linear phase lead), times the learning gain γ:
  (L e)_j = γ (K_p e_{j+1} + K_d (e_{j+1} − e_j)/T + K_i T Σ_{i≤j+1} e_i), with the error taken as zero past the
  window's end. With P the lifted nominal closed-loop map from the correction to the error (e = e_0 − P u),
  L P is the servo's complementary sensitivity, ≈ 1 below its bandwidth, so each cycle removes the share γ of
  the repeating error there.
* Q is a zero-phase low-pass: the second-order Butterworth run forward and then backward over the window, each
  from rest, Q = Hᵀ H, so ‖Q‖₂ ≤ 1 (``scipy.signal.filtfilt``'s padded edges would not keep that bound) and the
  correction ends at zero at the window's end. Above the servo's bandwidth the closed loop's phase lag makes
  |1 − γ L P| exceed 1, where learning would amplify: Q cuts the correction off below it, and keeps the encoder's
  quantisation, which L's derivative raises, out of the learned torque. Its corner per joint
  (:func:`design_learning`) is the highest up to half the servo bandwidth (ω / 4π) at which both convergence
  factors below stay within ``FACTOR_LIMIT`` at every link inertia the joint meets: a joint whose loop is lightly
  damped at its heaviest pose (the Stanford arm's waist, its gains set at home) learns only below that resonance.
  With ``corner_per_move`` the corner is set per move and joint instead, on the link inertias that move meets
  (± ``INERTIA_MARGIN``), up to ``MOVE_CORNER_CAP`` of Nyquist: the factors alone bound it.
* Π projects the result onto what the amplifier can deliver beside the controller's own feedforward
  (:func:`admissible_correction`): where the drive clips, the correction has no effect, and an unprojected
  update would grow there cycle after cycle.
* β_k is the step: 1 for the first ``full_updates`` updates, then ``full_updates`` / (k + 1) for the update after
  cycle k + 1 (a Robbins–Monro step, Σβ = ∞, Σβ² < ∞). Part of what a cycle measures does not repeat (where the
  fine moves start on the settle's 5 ms checks, stick-slip), and a full step carries all of it into the next
  cycle's correction, which then never settles. The relaxed step averages it out and keeps the full step's fixed
  point, u = Π Q (u + L e).

Convergence (Bristow, Tharayil & Alleyne 2006; Norrlöf & Gunnarsson 2002): the change of the correction from
cycle to cycle obeys Δu_{k+1} = Q (I − L P) Δu_k on the nominal linearised loop, so the update converges
monotonically in the 2-norm when

    ρ = ‖Q (I − L P)‖₂ < 1,

and then ‖Δu_{k+1}‖ ≤ ρ ‖Δu_k‖ and e_k − e_∞ = −P (u_k − u_∞) falls geometrically at ρ; with the relaxed step,
‖Δu_{k+1}‖ ≤ (1 − β_k (1 − ρ)) ‖Δu_k‖, still monotone. :func:`convergence_factor`
computes ρ per joint on the lifted sampled loop of :mod:`~csm_pipeline.execution.flexible_loop` (the datasheet's
drive, the nominal link inertias, the servo's gains: the same loop whose margin sets ``max``) over a window of
given length. Its long-window limit in the window's interior is the frequency-domain factor
sup_ω |Q(e^{jωT})| |1 − γ L P(e^{jωT})|, independent of the moves' lengths; but at the window's end, where L reads
the error ahead past it and Q's backward pass starts from rest, a correction can grow even where that factor is
below 1 (with the corner high and the phase lead long: the Stanford arm's wrists at 220 Hz, ρ = 1.6 where the
frequency factor was 0.9). ρ grows with the window and, where the end sets it, is within 1 % of its long-window
value by ``CHECK_TICKS``, so :func:`design_learning` bounds both: the frequency factor and ρ over ``CHECK_TICKS``.

Indexing: the settle waits differ from cycle to cycle, so the correction is indexed per move by the tick since
that move's own start (its trajectory's tick k, wherever the cycle's earlier settles put it), over a window of
fixed length: the trajectory's ticks and ``settle_window_s`` more. A move ends where its error is largest (the
motor slowing into its friction, the link still swinging), and a correction forced to zero at the trajectory's
last tick could not reach it. The window is played whole whatever the settle does: where the settle ends sooner,
its rest adds to the next step's (:func:`~csm_pipeline.execution.simulate.simulate`), so the map from a
window's correction to that window's error is the same every cycle, as the design assumes, and no settle cuts a
learned torque off mid-way. After the window the correction is zero; the rest of a longer settle is not
learned: its length is not repeatable, and the servo's integral holds the arm there.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.signal import butter, filtfilt, freqz, lfilter
from scipy.sparse.linalg import svds

from csm_pipeline.errors import ConfigError
from csm_pipeline.execution.control_laws import ControlLaw
from csm_pipeline.execution.drive_feedforward import DriveFeedforward
from csm_pipeline.execution.flexible_loop import JointDrive, loop_matrix
from csm_pipeline.execution.metrics import ControllerMetrics, run_metrics
from csm_pipeline.execution.servo import ServoGains
from csm_pipeline.execution.simulate import SimulationConfig, SimulationLog, simulate
from csm_pipeline.execution.trajectory_source import segment_ticks
from csm_pipeline.planning.plan import Plan
from csm_pipeline.robots import Robot
from csm_pipeline.robots.drive import DriveParameters
from csm_pipeline.tasks import Task
from csm_pipeline.world.sensors import velocity_filter_alpha
from csm_pipeline.world.task_analysis import segment_link_inertias

LEAD_TICKS = 1  # the torque of tick j is applied from tick j + 1: its effect is read one tick later
FILTER_ORDER = 2
DEFAULT_GAIN = 0.5
DEFAULT_SETTLE_WINDOW_S = 0.1
# full steps before they shrink: the repeating error falls to (1 − γ)³ = 1/8 of its first on the nominal loop first
DEFAULT_FULL_UPDATES = 3
CORNER_FRACTION = 0.5  # of the servo bandwidth: below where the loop's phase lag turns |1 − γ L P| above 1
FACTOR_LIMIT = 0.9  # the designed factor's ceiling: a margin for the world's departure from the nominal loop
CORNER_BISECTIONS = 20
# the lifted factor's check window (ticks): it grows with the window, and where the window's ends set it (the
# error read ahead past the end, Q from rest) it is within 1 % of its long-window value by then
CHECK_TICKS = 200
LIFTED_BISECTIONS = 12  # over the 10 octaves below the frequency-domain corner: 0.2 % of an octave
FREQUENCIES = 2000
CORRECTION_SLOT = 6  # loop_matrix's state entry of the command computed at a tick (applied from the next)
OUTPUT_SLOTS = {"motor": 0, "link-estimate": 2}  # loop_matrix's state entry each error source measures: θ_m, q
DENSE_NORM_TICKS = 400  # up to this window the 2-norm is taken from the full SVD, above by Lanczos
MOVE_KINDS = ("gross", "fine")
INERTIA_MARGIN = 0.2  # a per-move design's margin on the move's nominal link inertias: model error, payload
MOVE_CORNER_CAP = 0.9  # of the Nyquist frequency: a per-move corner's ceiling, the factor bounding it below
ESTIMATE_CORNER_HZ = 60.0  # the link estimate's low-pass: above the drives' swing (10–50 Hz), below most counts' noise


@dataclass(frozen=True)
class LearningConfig:
    """``cycles``: how many times the cycle runs (the first without a correction); ``gain``: γ, the share of
    the servo's PID applied to one cycle's error, 0 < γ ≤ 1; ``corner_hz``: Q's corner, one for every joint
    (None: per joint, :func:`design_learning`'s); ``settle_window_s``: how far into each move's settle the
    correction reaches (s, ≥ 0); ``error_source``: what e is, ``"motor"`` (the encoder's error, what the servo
    acts on) or ``"link-estimate"`` (the link's, estimated from the encoder and the commands by
    :func:`link_estimate`); ``corner_per_move``: Q's corner set per move and joint on the link inertias that
    move meets (± ``INERTIA_MARGIN``) instead of per joint on the whole task's, and up to ``MOVE_CORNER_CAP`` of
    the Nyquist frequency rather than half the servo bandwidth (ignored where ``corner_hz`` is set);
    ``lead_ticks``: how far ahead L reads the error (≥ 1; the loop's delay is one tick, more is the linear phase
    lead of Longman 2000, which keeps 1 − γ L P inside the unit circle past the loop's lag); ``full_updates``: how
    many updates take the full step before the steps shrink as ``full_updates`` / (k + 1) (None: every step
    full)."""

    cycles: int = 10
    gain: float = DEFAULT_GAIN
    corner_hz: float | None = None
    settle_window_s: float = DEFAULT_SETTLE_WINDOW_S
    error_source: str = "motor"
    corner_per_move: bool = False
    lead_ticks: int = LEAD_TICKS
    full_updates: int | None = DEFAULT_FULL_UPDATES

    def checked(self, period_s: float) -> LearningConfig:
        if isinstance(self.cycles, bool) or not isinstance(self.cycles, int) or self.cycles < 1:
            raise ConfigError("learning", "cycles", self.cycles, "must be an integer >= 1")
        if isinstance(self.gain, bool) or not isinstance(self.gain, (int, float)) or not (0.0 < self.gain <= 1.0):
            raise ConfigError("learning", "gain", self.gain, "must be a number in (0, 1]")
        nyquist_hz = 0.5 / period_s
        corner = self.corner_hz
        if corner is not None and (
            isinstance(corner, bool)
            or not isinstance(corner, (int, float))
            or not (np.isfinite(corner) and 0.0 < corner < nyquist_hz)
        ):
            raise ConfigError(
                "learning",
                "corner_hz",
                corner,
                f"must be a number in (0, {nyquist_hz:g}) Hz, below the control rate's Nyquist frequency",
            )
        window = self.settle_window_s
        if (
            isinstance(window, bool)
            or not isinstance(window, (int, float))
            or not (np.isfinite(window) and window >= 0)
        ):
            raise ConfigError("learning", "settle_window_s", window, "must be a finite number >= 0 (s)")
        lead = self.lead_ticks
        if isinstance(lead, bool) or not isinstance(lead, int) or lead < 1:
            raise ConfigError("learning", "lead_ticks", lead, "must be an integer >= 1")
        full = self.full_updates
        if full is not None and (isinstance(full, bool) or not isinstance(full, int) or full < 1):
            raise ConfigError("learning", "full_updates", full, "must be an integer >= 1, or None (every step full)")
        if not isinstance(self.corner_per_move, bool):
            raise ConfigError("learning", "corner_per_move", self.corner_per_move, "must be true or false")
        if self.error_source not in OUTPUT_SLOTS:
            raise ConfigError("learning", "error_source", self.error_source, f"one of {', '.join(OUTPUT_SLOTS)}")
        return self


@dataclass(frozen=True)
class LearningDesign:
    """The update as designed for one servo: γ, Q's corner per joint (Hz), the settle window (s) and, per joint,
    its factor over its drives, the larger of sup_ω |Q| |1 − γ L P| and ‖Q (I − L P)‖₂ over ``CHECK_TICKS``
    (< 1: monotone convergence on the nominal loop); per joint, the error source it learns from (empty: the motor's
    for all) and, where one is ``"link-estimate"``, the datasheet drive its estimate uses; for a per-move design,
    per move and joint its corner, its factor and the drives it was designed on."""

    gain: float
    corner_hz: np.ndarray
    settle_window_s: float
    factor: np.ndarray
    error_sources: tuple[str, ...] = ()
    drive: DriveParameters | None = None
    segment_corner_hz: tuple[np.ndarray, ...] = ()
    segment_factor: tuple[np.ndarray, ...] = ()
    lead_ticks: int = LEAD_TICKS
    segment_drives: tuple[tuple[tuple[JointDrive, ...], ...], ...] = ()  # per move and joint, the drives designed on
    full_updates: int | None = None  # LearningConfig.full_updates (None: every step full)
    crossover_hz: tuple[float, ...] = ()  # per joint, the servo's integral corner (the link estimate's hand-over)

    def step(self, updates: int) -> float:
        """β, the step of the update after ``updates`` earlier ones (from 0)."""
        if self.full_updates is None or updates < self.full_updates:
            return 1.0
        return self.full_updates / (updates + 1)

    def corner(self, segment_index: int, joint_index: int) -> float:
        """Q's corner (Hz) on one move and joint: the move's own (``corner_per_move``), else the joint's."""
        corners = self.segment_corner_hz[segment_index] if self.segment_corner_hz else self.corner_hz
        return float(corners[joint_index])

    def source(self, joint_index: int) -> str:
        """The error source joint ``joint_index`` learns from."""
        return self.error_sources[joint_index] if self.error_sources else "motor"

    def window_ticks(self, segment, period_s: float) -> int:
        """The ticks of one move's window: its trajectory's and ``settle_window_s`` of its settle."""
        return segment_ticks(segment.duration_s, period_s) + round(self.settle_window_s / period_s)


@dataclass(frozen=True)
class LearnedCorrection:
    """Per plan segment (``plan.segments`` order), the torque (N·m or N) added at each tick of its window (its
    trajectory, then the start of its settle): (rows, n), row k at the segment's k-th tick from its own start.
    ``updates``: how many cycles it has learned from."""

    torque: tuple[np.ndarray, ...]
    updates: int = 0

    @classmethod
    def zero(cls, plan: Plan, design: LearningDesign, period_s: float) -> LearnedCorrection:
        n = len(plan.joint_names)
        return cls(tuple(np.zeros((design.window_ticks(s, period_s), n)) for s in plan.segments))


@dataclass(frozen=True)
class LearningRun:
    """The cycles of one plan in one world: each cycle's log and the correction it ran with, the correction
    learned from the last cycle (to run next), and the design."""

    logs: tuple[SimulationLog, ...]
    corrections: tuple[LearnedCorrection, ...]
    learned: LearnedCorrection
    design: LearningDesign

    def metrics(self) -> list[ControllerMetrics]:
        """Per cycle (the first at index 0), its :func:`~csm_pipeline.execution.metrics.run_metrics`."""
        return [run_metrics(log) for log in self.logs]


def zero_phase_filter(x: np.ndarray, corner_hz: float, period_s: float) -> np.ndarray:
    """Q x (along axis 0): the Butterworth low-pass of ``FILTER_ORDER`` at ``corner_hz`` forward, then backward,
    each from rest (Q = Hᵀ H: zero phase, symmetric, ‖Q‖₂ ≤ 1)."""
    b, a = butter(FILTER_ORDER, corner_hz / (0.5 / period_s))
    forward = lfilter(b, a, np.asarray(x, dtype=float), axis=0)
    return lfilter(b, a, forward[::-1], axis=0)[::-1]


def learning_operator(
    e: np.ndarray, kp: float, kd: float, ki: float, gain: float, period_s: float, lead_ticks: int = LEAD_TICKS
) -> np.ndarray:
    """L e for one joint's error over one window (ticks,): γ times the servo's PID on the error ``lead_ticks``
    ahead, the error zero past the window's end."""
    ticks = len(e)
    padded = np.r_[np.asarray(e, dtype=float), np.zeros(lead_ticks)]
    ahead = padded[lead_ticks : lead_ticks + ticks]
    before = padded[lead_ticks - 1 : lead_ticks - 1 + ticks]
    integral = period_s * np.cumsum(padded)[lead_ticks : lead_ticks + ticks]
    return gain * (kp * ahead + kd * (ahead - before) / period_s + ki * integral)


def link_estimate(
    theta_m: np.ndarray,
    tau_commanded: np.ndarray,
    drive: DriveParameters,
    effort_limits: np.ndarray,
    period_s: float,
    corner_hz: float = ESTIMATE_CORNER_HZ,
) -> np.ndarray:
    """The link position q̂ (ticks, n) estimated after a cycle from what the controller has: its motor encoder
    readings θ_m and its own commands, with the datasheet's drive. The motor's torque balance gives the
    transmission's torque, τ_s = τ_m − J_m θ̈_m − b θ̇_m − τ_c s(θ̇_m), and the spring-damper its deflection d,
    D ḋ + K d = τ_s; then q̂ = θ_m − d. τ_m is the command saturated at the effort limits, applied one tick
    after it is computed (the current loop's lag, a fraction of a tick, left out) and averaged over the two
    ticks a central second difference spans; θ_m and τ_m both pass the same zero-phase low-pass at
    ``corner_hz`` (offline, so its phase is free), which keeps the encoder's counts out of θ̈_m. The Coulomb
    sign s ramps linearly over one count per tick: at rest the friction is anything within ±τ_c, taken as 0."""
    T = period_s
    theta = np.asarray(theta_m, dtype=float)
    applied = np.clip(np.asarray(tau_commanded, dtype=float), -effort_limits, effort_limits)
    held = np.vstack([applied[:1], applied[:-1]])  # the torque over [t_k, t_k+1): the command of tick k − 1
    torque = 0.5 * (np.vstack([held[:1], held[:-1]]) + held)  # the mean over [t_k−1, t_k+1)
    b, a = butter(FILTER_ORDER, corner_hz / (0.5 / T))
    theta_f = filtfilt(b, a, theta, axis=0)
    torque_f = filtfilt(b, a, torque, axis=0)
    velocity = np.gradient(theta_f, T, axis=0)
    acceleration = np.gradient(velocity, T, axis=0)
    ramp = drive.encoder_resolution / T
    sign = np.clip(velocity / ramp, -1.0, 1.0)
    spring = (
        torque_f
        - drive.motor_inertia * acceleration
        - drive.viscous_friction * velocity
        - drive.coulomb_friction * sign
    )
    # D ḋ + K d = τ_s, exact for τ_s held over each tick (D = 0: d = τ_s / K)
    pole = np.exp(-drive.stiffness * T / np.where(drive.damping > 0, drive.damping, np.inf))
    static = spring / drive.stiffness
    deflection = np.empty_like(static)
    deflection[0] = static[0]
    for k in range(1, len(static)):
        deflection[k] = pole * deflection[k - 1] + (1.0 - pole) * static[k]
    return theta_f - deflection


def learned_error(
    log: SimulationLog,
    period_s: float,
    sources: Sequence[str] = (),
    drive: DriveParameters | None = None,
    crossover_hz: Sequence[float] = (),
) -> np.ndarray:
    """The error (ticks, n) the controller learns from, over the whole log. ``sources``, per joint (empty: all
    ``"motor"``): ``"motor"``, the motor-side error e_m = θ_d + δ − θ_m; ``"link-estimate"``, the link's,
    e_l = θ_d − q̂ (:func:`link_estimate` with the datasheet ``drive``), above the joint's ``crossover_hz`` (the
    servo's integral corner) and the motor's below it: e = e_l − Q_c (e_l − e_m), Q_c the zero-phase low-pass
    (:func:`crossover_filter`) at the crossover. Below it the integral holds the motor on its setpoint, so no
    torque moves the link there: what the link's error has beyond the motor's is the deflection the datasheet
    mispredicts under the link's own load."""
    if log.transmission_offset is None:
        raise ConfigError(
            "learning",
            "log",
            log.controller,
            "has no transmission offset: learning needs the controller's own motor setpoint (a log from simulate)",
        )
    error = log.q_d + log.transmission_offset - log.q_measured
    estimated = [i for i, source in enumerate(sources) if source == "link-estimate"]
    if estimated:
        if drive is None:
            raise ConfigError("learning", "drive", None, "the link estimate needs the datasheet's drive")
        if len(crossover_hz) != len(sources):
            raise ConfigError(
                "learning", "crossover_hz", tuple(crossover_hz), "one crossover per joint for the link estimate"
            )
        link = log.q_d - link_estimate(log.q_measured, log.tau_commanded, drive, log.effort_limits, period_s)
        for i in estimated:
            error[:, i] = link[:, i] - crossover_filter(link[:, i] - error[:, i], crossover_hz[i], period_s)
    return error


def move_errors(
    log: SimulationLog,
    plan: Plan,
    rows: Sequence[int],
    period_s: float,
    sources: Sequence[str] = (),
    drive: DriveParameters | None = None,
    crossover_hz: Sequence[float] = (),
) -> list[np.ndarray | None]:
    """Per plan segment, the error (``rows[m]``, n) the controller learns from (:func:`learned_error`) from the
    move's start tick on (row k at its k-th tick, through whatever steps follow it), zero past the log's end;
    None for a move the log does not hold through its trajectory (a run that stopped before)."""
    return _move_windows(log, plan, rows, period_s, sources, drive, crossover_hz)[0]


def _move_windows(
    log: SimulationLog,
    plan: Plan,
    rows: Sequence[int],
    period_s: float,
    sources: Sequence[str],
    drive: DriveParameters | None,
    crossover_hz: Sequence[float],
) -> tuple[list[np.ndarray | None], list[tuple[int, int] | None]]:
    """:func:`move_errors`' windows, and the log rows each covers (:func:`_window_spans`)."""
    error = learned_error(log, period_s, sources, drive, crossover_hz)
    spans = _window_spans(log, plan, rows, period_s)
    return [_windowed(error, span, count) for span, count in zip(spans, rows, strict=True)], spans


def _window_spans(log: SimulationLog, plan: Plan, rows: Sequence[int], period_s: float) -> list[tuple[int, int] | None]:
    """Per plan segment, the log rows its window covers, (first row, count), the count cut at the log's end; None
    for a move the log does not hold through its trajectory."""
    ticks = np.rint(log.t / period_s).astype(np.int64)
    starts = {step.step_index: step for step in log.steps if step.kind in MOVE_KINDS}
    spans: list[tuple[int, int] | None] = []
    for segment, count in zip(plan.segments, rows, strict=True):
        step = starts.get(segment.step_index)
        if step is None:
            spans.append(None)
            continue
        start = round(step.t_start_s / period_s)
        length = min(count, int(ticks[-1]) + 1 - start)
        first = int(np.searchsorted(ticks, start))
        held = ticks[first : first + length]
        whole = held.size == length and np.all(held == start + np.arange(length))
        spans.append(None if length < segment_ticks(segment.duration_s, period_s) or not whole else (first, length))
    return spans


def _windowed(values: np.ndarray, span: tuple[int, int] | None, count: int) -> np.ndarray | None:
    """``count`` rows of ``values`` from the span's first row, zero past the span; None without a span."""
    if span is None:
        return None
    first, length = span
    window = np.zeros((count, values.shape[1]))
    window[:length] = values[first : first + length]
    return window


def admissible_correction(u: np.ndarray, feedforward: np.ndarray, effort_limits: np.ndarray) -> np.ndarray:
    """The correction ``u`` (rows, n) projected onto what the amplifier can deliver on top of the controller's own
    feedforward ``feedforward`` (rows, n): f + u within ±``effort_limits``, the box widened to hold zero where f
    alone is beyond them (there the correction may only pull back). Where the amplifier clips, a correction has no
    effect and the error it should remove stays, so an unprojected update grows without bound there (windup);
    projected, it stops at the limit. A projection onto a box is nonexpansive, so with the box fixed the update
    keeps its contraction ρ."""
    low = np.minimum(-effort_limits - feedforward, 0.0)
    high = np.maximum(effort_limits - feedforward, 0.0)
    return np.clip(u, low, high)


def update_correction(
    correction: LearnedCorrection,
    log: SimulationLog,
    plan: Plan,
    gains: ServoGains,
    design: LearningDesign,
    period_s: float,
) -> LearnedCorrection:
    """u ← (1 − β) u + β Π Q (u + L e) per move and joint, from the error the controller measured in ``log`` (a
    cycle run with ``correction``), Π the projection onto what the amplifier can deliver beside the controller's own
    feedforward in that cycle (:func:`admissible_correction`, applied to the result too), β the design's step after
    ``correction.updates`` updates; a move the log does not hold keeps its correction."""
    if log.torque_offset is None:
        raise ConfigError(
            "learning", "log", log.controller, "has no torque offset: the update needs the correction it played"
        )
    n = len(plan.joint_names)
    rows = [u.shape[0] for u in correction.torque]
    errors, spans = _move_windows(log, plan, rows, period_s, design.error_sources, design.drive, design.crossover_hz)
    feedforward = log.tau_model - log.torque_offset  # the controller's own model torque, without the correction
    beta = design.step(correction.updates)
    torque = []
    for m, (u, e, span) in enumerate(zip(correction.torque, errors, spans, strict=True)):
        if e is None:
            torque.append(u)
            continue
        updated = np.empty_like(u)
        for i in range(n):
            step = learning_operator(
                e[:, i], gains.kp[i], gains.kd[i], gains.ki[i], design.gain, period_s, design.lead_ticks
            )
            updated[:, i] = zero_phase_filter(u[:, i] + step, design.corner(m, i), period_s)
        own = _windowed(feedforward, span, len(u))
        updated = admissible_correction(updated, own, log.effort_limits)
        if beta < 1.0:
            updated = admissible_correction((1.0 - beta) * u + beta * updated, own, log.effort_limits)
        torque.append(updated)
    return LearnedCorrection(tuple(torque), correction.updates + 1)


def _joint_loop(gains: ServoGains, i: int, joint: JointDrive, period_s: float, alpha: float) -> np.ndarray:
    bandwidth = float(np.broadcast_to(gains.bandwidth_rad_s, gains.kp.shape)[i])
    return loop_matrix(bandwidth, gains.damping, float(gains.nominal_inertia[i]), joint, period_s, alpha)


def nominal_lifted_map(
    gains: ServoGains,
    joint_index: int,
    joint: JointDrive,
    period_s: float,
    alpha: float,
    ticks: int,
    source: str = "motor",
) -> np.ndarray:
    """P (ticks × ticks): the response at tick k of what ``source`` measures to a unit correction at tick j, on one
    joint's nominal sampled loop (:func:`~csm_pipeline.execution.flexible_loop.loop_matrix`, the servo's gains);
    the error falls by P u. The motor's position, or for the link estimate the link's above the servo's integral
    corner and the motor's below it (:func:`learned_error`): P_l − Q_c (P_l − P_m)."""
    matrix = _joint_loop(gains, joint_index, joint, period_s, alpha)
    state = np.zeros(matrix.shape[0])
    state[CORRECTION_SLOT] = 1.0
    response = np.zeros((ticks, matrix.shape[0]))  # row k: the loop's state k ticks after the unit correction
    for k in range(1, ticks):
        response[k] = state
        state = matrix @ state
    motor = _lower_toeplitz(response[:, OUTPUT_SLOTS["motor"]])
    if source == "motor":
        return motor
    link = _lower_toeplitz(response[:, OUTPUT_SLOTS["link-estimate"]])
    return link - crossover_filter(link - motor, crossover_frequency(gains, joint_index), period_s)


def _lower_toeplitz(response: np.ndarray) -> np.ndarray:
    """The lifted map (ticks × ticks) of a time-invariant response: column j the response delayed by j ticks."""
    ticks = len(response)
    lifted = np.zeros((ticks, ticks))
    for j in range(ticks):
        lifted[j:, j] = response[: ticks - j]
    return lifted


def crossover_filter(x: np.ndarray, corner_hz: float, period_s: float) -> np.ndarray:
    """The link estimate's hand-over low-pass (along axis 0): the Butterworth of ``FILTER_ORDER`` at ``corner_hz``
    forward and backward, each started in the steady state of its edge value (``filtfilt``), so that an offset
    reaching the log's ends (a cycle ends held at home) passes whole; zero phase. It filters a measurement, not the
    correction, so Q's norm bound has no say here."""
    b, a = butter(FILTER_ORDER, corner_hz / (0.5 / period_s))
    return filtfilt(b, a, np.asarray(x, dtype=float), axis=0, padtype="constant")


def crossover_frequency(gains: ServoGains, joint_index: int) -> float:
    """The servo's integral corner K_i / K_p (Hz) on one joint: where the link estimate hands over to the motor's
    error (:func:`learned_error`)."""
    return float(gains.ki[joint_index] / gains.kp[joint_index] / (2.0 * np.pi))


def iteration_matrix(
    design: LearningDesign,
    gains: ServoGains,
    joint_index: int,
    joint: JointDrive,
    period_s: float,
    alpha: float,
    ticks: int,
    segment_index: int | None = None,
) -> np.ndarray:
    """Q (I − L P) on one joint's nominal loop over a window of ``ticks``: Δu_{k+1} = Q (I − L P) Δu_k; Q at
    the joint's corner, or at one move's (``segment_index``, a per-move design)."""
    i = joint_index
    corner = design.corner_hz[i] if segment_index is None else design.corner(segment_index, i)
    update = _JointUpdate(design.gain, gains, i, joint, period_s, alpha, design.source(i), design.lead_ticks)
    return zero_phase_filter(update.lifted_residual(ticks), corner, period_s)


@dataclass(frozen=True)
class _JointUpdate:
    """One joint's update on one nominal drive, apart from Q: what Q's corner leaves alone, in frequency and lifted."""

    gain: float
    gains: ServoGains
    i: int
    joint: JointDrive
    period_s: float
    alpha: float
    source: str
    lead_ticks: int

    def frequency_residual(self) -> tuple[np.ndarray, np.ndarray]:
        """The frequencies ω (rad/s), ``FREQUENCIES`` log-spaced from 0.01 rad/s to Nyquist, and |1 − γ L P| there."""
        i, T, gains = self.i, self.period_s, self.gains
        matrix = _joint_loop(gains, i, self.joint, T, self.alpha)
        w = np.geomspace(0.01, np.pi / T, FREQUENCIES)
        z = np.exp(1j * w * T)
        entry = np.zeros(matrix.shape[0])
        entry[CORRECTION_SLOT] = 1.0
        identity = np.eye(matrix.shape[0])
        # P(z) = c (zI − M)⁻¹ b: the measured position's transfer from the correction
        shifted = z[:, None, None] * identity - matrix
        response = np.linalg.solve(shifted, np.broadcast_to(entry[:, None], (len(z), len(entry), 1)))[:, :, 0]
        plant = response[:, OUTPUT_SLOTS["motor"]]
        if self.source == "link-estimate":  # the link's above the integral corner, the motor's below: |H_c|² blends
            link = response[:, OUTPUT_SLOTS["link-estimate"]]
            plant = link - _zero_phase_gain(w, crossover_frequency(gains, i), T) * (link - plant)
        lead = z**self.lead_ticks
        learn = self.gain * (
            gains.kp[i] * lead + gains.kd[i] * lead * (1 - 1 / z) / T + gains.ki[i] * T * lead / (1 - 1 / z)
        )
        return w, np.abs(1.0 - learn * plant)

    def lifted_residual(self, ticks: int) -> np.ndarray:
        """I − L P over a window of ``ticks``: the lifted iteration before Q."""
        i, gains = self.i, self.gains
        lifted = nominal_lifted_map(gains, i, self.joint, self.period_s, self.alpha, ticks, self.source)
        learned = np.column_stack(
            [
                learning_operator(
                    column, gains.kp[i], gains.kd[i], gains.ki[i], self.gain, self.period_s, self.lead_ticks
                )
                for column in lifted.T
            ]
        )
        return np.eye(ticks) - learned


def convergence_factor(
    design: LearningDesign,
    gains: ServoGains,
    drives: Sequence[Sequence[JointDrive]],
    period_s: float,
    ticks: int,
    alpha: float | None = None,
    segment_index: int | None = None,
) -> np.ndarray:
    """Per joint, ρ = ‖Q (I − L P)‖₂ over a window of ``ticks``, the largest over that joint's ``drives`` (its
    nominal linear drive at several link inertias, e.g. the task's smallest and largest, or one move's); < 1: the
    update converges monotonically on the nominal loop. ``alpha``: the encoders' velocity filter pole (None: the
    realistic world's at ``period_s``); ``segment_index``: Q at that move's corners (a per-move design)."""
    alpha = velocity_filter_alpha(period_s) if alpha is None else alpha
    factors = []
    for i, variants in enumerate(drives):
        norms = []
        for joint in variants:
            matrix = iteration_matrix(design, gains, i, joint, period_s, alpha, ticks, segment_index)
            if ticks <= DENSE_NORM_TICKS:
                norms.append(float(np.linalg.norm(matrix, 2)))
            else:
                start = np.ones(ticks)  # a fixed start vector: the same answer every call
                norms.append(float(svds(matrix, k=1, return_singular_vectors=False, v0=start)[0]))
        factors.append(max(norms))
    return np.array(factors)


def frequency_factor(
    gain: float,
    corner_hz: float,
    gains: ServoGains,
    joint_index: int,
    joint: JointDrive,
    period_s: float,
    alpha: float,
    source: str = "motor",
    lead_ticks: int = LEAD_TICKS,
) -> float:
    """sup_ω |Q(e^{jωT})| |1 − γ L(e^{jωT}) P(e^{jωT})| on one joint's nominal loop, over ``FREQUENCIES`` points
    log-spaced from 0.01 rad/s to Nyquist: the lifted factor's limit for long windows. P is the map to what
    ``source`` measures (the motor position, or the link's); L reads the error ``lead_ticks`` ahead."""
    update = _JointUpdate(gain, gains, joint_index, joint, period_s, alpha, source, lead_ticks)
    return _filtered_sup(*update.frequency_residual(), corner_hz, period_s)


def _filtered_sup(w: np.ndarray, residual: np.ndarray, corner_hz: float, period_s: float) -> float:
    """sup_ω |Q(e^{jωT})| × ``residual``, Q the zero-phase Butterworth at ``corner_hz``."""
    return float(np.max(_zero_phase_gain(w, corner_hz, period_s) * residual))


def _zero_phase_gain(w: np.ndarray, corner_hz: float, period_s: float) -> np.ndarray:
    """|H(e^{jωT})|² at ``w`` (rad/s): the gain of the Butterworth of ``FILTER_ORDER`` at ``corner_hz`` run forward
    and backward (:func:`zero_phase_filter`, :func:`crossover_filter`)."""
    b, a = butter(FILTER_ORDER, corner_hz / (0.5 / period_s))
    _, response = freqz(b, a, worN=w * period_s)
    return np.abs(response) ** 2


def design_learning(
    learning: LearningConfig,
    gains: ServoGains,
    drives: Sequence[Sequence[JointDrive]],
    period_s: float,
    alpha: float | None = None,
    drive: DriveParameters | None = None,
    segment_drives: Sequence[Sequence[Sequence[JointDrive]]] | None = None,
) -> LearningDesign:
    """Q's corner per joint: ``learning.corner_hz``, or the highest up to ``CORNER_FRACTION`` × the servo
    bandwidth / 2π at which :func:`frequency_factor` (for the joint's error source's output) and the lifted factor
    over ``CHECK_TICKS`` both stay within ``FACTOR_LIMIT`` on every one of the joint's ``drives`` (bisection), and
    the larger factor there. ``drive``: the
    datasheet's, which the link estimate needs. With ``error_source`` ``"link-estimate"`` a joint learns from the
    link estimate only where its link, at its heaviest over the task, has at least the rotor's inertia: the
    transmission then carries the torque that moves the link, and the estimate's τ_s is not the small difference of
    the motor's large torques (J_m θ̈_m, friction), whose datasheet errors would make it; else the joint learns
    from the motor's error. ``segment_drives``: per plan segment,
    per joint, its nominal drives at the link inertias that move meets, for ``learning.corner_per_move``: there
    each move's corner is the highest up to ``MOVE_CORNER_CAP`` × Nyquist at which both factors stay within
    ``FACTOR_LIMIT`` on those drives with their link inertias ± ``INERTIA_MARGIN``."""
    learning.checked(period_s)
    if learning.error_source == "link-estimate":
        if drive is None:
            raise ConfigError(
                "learning", "error_source", "link-estimate", "the link estimate needs the datasheet's drive"
            )
        heavy = [max(v.link_inertia for v in variants) >= variants[0].motor_inertia for variants in drives]
        sources = tuple("link-estimate" if ok else "motor" for ok in heavy)
    else:
        sources = ("motor",) * len(drives)
    alpha = velocity_filter_alpha(period_s) if alpha is None else alpha
    bandwidth_hz = np.broadcast_to(gains.bandwidth_rad_s, gains.kp.shape) / (2.0 * np.pi)

    # what Q's corner leaves alone, per joint and drive, computed once for all the corners the bisections try
    residuals: dict[tuple[int, JointDrive], tuple[tuple[np.ndarray, np.ndarray], np.ndarray]] = {}

    def residual(i: int, joint: JointDrive) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
        if (i, joint) not in residuals:
            update = _JointUpdate(learning.gain, gains, i, joint, period_s, alpha, sources[i], learning.lead_ticks)
            residuals[i, joint] = (update.frequency_residual(), update.lifted_residual(CHECK_TICKS))
        return residuals[i, joint]

    def factor(i: int, corner: float, variants: Sequence[JointDrive]) -> float:
        return max(_filtered_sup(*residual(i, joint)[0], corner, period_s) for joint in variants)

    def lifted(i: int, corner: float, variants: Sequence[JointDrive]) -> float:
        return max(
            float(np.linalg.norm(zero_phase_filter(residual(i, joint)[1], corner, period_s), 2)) for joint in variants
        )

    def highest(within: Callable[[float], bool], low: float, high: float, steps: int) -> float:
        """The highest corner in [low, high] (log bisection) that ``within`` accepts, ``within(low)`` assumed."""
        if within(high):
            return high
        for _ in range(steps):
            middle = np.sqrt(low * high)
            low, high = (middle, high) if within(middle) else (low, middle)
        return low

    def designed(i: int, variants: Sequence[JointDrive], high: float) -> tuple[float, float]:
        if learning.corner_hz is not None:
            corner = float(learning.corner_hz)
        else:
            corner = highest(lambda c: factor(i, c, variants) <= FACTOR_LIMIT, high / 2.0**10, high, CORNER_BISECTIONS)
            corner = highest(
                lambda c: lifted(i, c, variants) <= FACTOR_LIMIT, corner / 2.0**10, corner, LIFTED_BISECTIONS
            )
        return corner, max(factor(i, corner, variants), lifted(i, corner, variants))

    corners, factors = [], []
    for i in range(len(drives)):
        corner, worst = designed(i, drives[i], min(CORNER_FRACTION * bandwidth_hz[i], 0.9 * 0.5 / period_s))
        corners.append(corner)
        factors.append(worst)
    segment_corners, segment_factors, designed_on = [], [], []
    if learning.corner_per_move and learning.corner_hz is None:
        if segment_drives is None:
            raise ConfigError("learning", "corner_per_move", True, "a per-move design needs each move's drives")
        for per_joint in segment_drives:
            widened = tuple(_widened(variants) for variants in per_joint)
            pairs = [designed(i, variants, MOVE_CORNER_CAP * 0.5 / period_s) for i, variants in enumerate(widened)]
            segment_corners.append(np.array([c for c, _ in pairs]))
            segment_factors.append(np.array([f for _, f in pairs]))
            designed_on.append(widened)
    return LearningDesign(
        float(learning.gain),
        np.array(corners),
        float(learning.settle_window_s),
        np.array(factors),
        sources,
        drive if "link-estimate" in sources else None,
        tuple(segment_corners),
        tuple(segment_factors),
        learning.lead_ticks,
        tuple(designed_on),
        learning.full_updates,
        tuple(crossover_frequency(gains, i) for i in range(len(drives))) if "link-estimate" in sources else (),
    )


def _widened(variants: Sequence[JointDrive]) -> tuple[JointDrive, ...]:
    """The smallest and largest link inertia of ``variants``, each ± ``INERTIA_MARGIN``."""
    inertias = [v.link_inertia for v in variants]
    low = min(variants, key=lambda v: v.link_inertia)
    return (
        replace(low, link_inertia=(1.0 - INERTIA_MARGIN) * min(inertias)),
        replace(low, link_inertia=(1.0 + INERTIA_MARGIN) * max(inertias)),
    )


def move_drives(
    drives: Sequence[Sequence[JointDrive]], model: Robot, plan: Plan, task: Task
) -> list[list[list[JointDrive]]]:
    """Per plan segment and joint, the joint's datasheet drive (``drives[i][0]``) at the smallest and largest link
    inertia of ``model`` over that move (:func:`~csm_pipeline.world.task_analysis.segment_link_inertias`): what a
    per-move design (``corner_per_move``) is designed on."""
    base = [joint[0] for joint in drives]
    return [
        [[replace(base[i], link_inertia=float(x)) for x in (low[i], high[i])] for i in range(len(drives))]
        for low, high in segment_link_inertias(model, plan, task)
    ]


def simulate_cycles(
    plan: Plan,
    robot: Robot,
    task: Task,
    law: ControlLaw,
    gains: ServoGains,
    config: SimulationConfig,
    feedforward: DriveFeedforward | None,
    learning: LearningConfig,
    drives: Sequence[Sequence[JointDrive]],
    initial: LearnedCorrection | None = None,
    progress: Callable[[int, float], None] | None = None,
    on_cycle: Callable[[int, SimulationLog], None] | None = None,
    model: Robot | None = None,
) -> LearningRun:
    """Run the plan ``learning.cycles`` times in one world (each cycle from the plan's start, the same seed),
    the controller learning its correction from each cycle for the next. ``drives``: per joint, the nominal
    linear drives the update is designed on (:func:`design_learning`; ConfigError where it does not converge);
    ``initial``: the correction of the first cycle (None: zero); ``progress``: called with the cycle (from 0)
    and its simulated time (s); ``on_cycle``: called with the cycle (from 0) and its log as each one ends;
    ``model``: the controller's model of ``robot``, which the update's design and link estimate use (None: the
    datasheet, ``robot`` itself; the world is always ``robot`` under ``config.world``)."""
    model = robot if model is None else model
    period = config.period_s
    if config.world.profile != "realistic":
        raise ConfigError(
            "learning",
            "world",
            config.world.profile,
            "learning's design is checked on the realistic world's drive loop: run it on the realistic world",
        )
    if len(drives) != robot.spec.num_joints:
        raise ConfigError("learning", "drives", len(drives), f"one list of drives per joint ({robot.spec.num_joints})")
    moves = move_drives(drives, model, plan, task) if learning.corner_per_move else None
    design = design_learning(learning, gains, drives, period, drive=model.spec.drive, segment_drives=moves)
    if np.any(design.factor >= 1.0) or any(np.any(f >= 1.0) for f in design.segment_factor):
        joints = ", ".join(str(i) for i in np.flatnonzero(design.factor >= 1.0))
        raise ConfigError(
            "learning",
            "corner_hz",
            learning.corner_hz,
            f"the update does not converge on the nominal "
            f"loop of joint(s) {joints} (factor {design.factor.max():.3g} >= 1): "
            "lower the gain or the corner, or leave the corner to the design",
        )
    correction = LearnedCorrection.zero(plan, design, period) if initial is None else initial
    logs, corrections = [], []
    for cycle in range(learning.cycles):
        report = None if progress is None else (lambda t, cycle=cycle: progress(cycle, t))
        log = simulate(plan, robot, task, law, gains, config, feedforward, report, torque_offsets=correction.torque)
        logs.append(log)
        corrections.append(correction)
        if on_cycle is not None:
            on_cycle(cycle, log)
        correction = update_correction(correction, log, plan, gains, design, period)
    return LearningRun(tuple(logs), tuple(corrections), correction, design)
