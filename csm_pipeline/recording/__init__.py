"""Rerun recordings of runs and sweeps: the only code that imports ``rerun``.

Usage (``run``)::

    from csm_pipeline.recording import RECORDING_FILE, record_run
    record_run(outcome, run_dir / RECORDING_FILE, spawn=spawn, connect_url=connect, warn=warn)

Usage (``sweep``)::

    from csm_pipeline.io import sweep_store
    runs = outcome.run_results                          # or sweep_store.collect(directory)
    logs = sweep_store.logs(directory, runs)
    record_sweep(runs, logs, directory / RECORDING_FILE, spawn=..., connect_url=..., warn=...)

or, incrementally, ``with open_recording(path, ...) as rec: rec.log_run(results, logs, sweep=True)`` per speed.

The file is always written (atomically, see :mod:`.stream`); viewers are optional and a viewer that cannot
be reached costs one warning. Everything is logged column by column (``send_columns``) after a run has been
simulated; static things (geometry, styles, paths, metrics) are logged once each.

Timelines
---------
``aligned_time``: the step-aligned time (:mod:`.alignment`, a duration timeline, s): every controller's step k
starts at the same instant, the step lasting as long as its slowest controller took, so the same motion of
every controller is drawn one over the other (the default blueprint's timeline). Every temporal entity is on it.
``sim_time``: simulation time (s), each run from 0, on the step logs (and the limit lines) only: a row of step k
at aligned time a was at simulation time ``a - (S_k - t_k)``, with ``S_k`` and ``t_k`` the aligned and simulation
times of that step's start entry in ``<P>/controllers/<c>/steps`` (the per-step table in ``metrics`` holds the
same ``t_start_s``). So the 1 kHz series carry one time column, not two.

Entity layout
-------------
``<P>`` is empty for ``run`` and ``/speed_<s>`` (``%g``: ``/speed_2``, ``/speed_0.5``) for each run of a
sweep; ``<c>`` a controller (``csm``, ``pd``, ``stanford``, ``computed-torque``, ``pd-max``, ``csm-1978``);
``<b>`` a body name of its model. One entity per controller and quantity, one series per joint (``Scalars``
with a batch of n scalars per row, in the robot's joint order); rows are control ticks (1 kHz) unless said
otherwise; nothing derived from another entity, and nothing every controller shares, is stored twice.

=================================================  ===========================================================
``<P>/plan/q_desired``                             Scalars (n series): the setpoints, once per run: the same
                                                   planned trajectory is played to every controller step by
                                                   step, so on ``aligned_time`` they coincide (within 2e-12);
                                                   at their changes (a held setpoint at the first and last
                                                   tick it is held: hold each row until the next to get a
                                                   controller's setpoint at any of its ticks, within 1e-9)
``<P>/controllers/<c>/q_actual``                   Scalars (n series): the true joint positions (rad or m),
                                                   in single precision (float32: within 2.4e-7 rad of the
                                                   simulation's for |q| < π, a 240th of the Stanford arm's
                                                   finest encoder count, 0.2 µm at a 1 m reach)
``<P>/controllers/<c>/q_desired``                  only for a controller whose setpoints differ from the plan
                                                   by more than 1e-9 at some tick (none today): its own, as
                                                   above (and its own ``world/<c>/tool_{path,point}/desired``)
``<P>/controllers/<c>/effort_ratio``               Scalars (n series): commanded torque / effort limit, in
                                                   single precision (relative 6e-8); the applied torque is
                                                   this clipped to [-1, 1] times the limit
``<P>/controllers/<c>/tool_error_mm``              Scalars: |p_actual − p_desired| of the tool point (mm)
``<P>/controllers/<c>/cell``                       Scalars: table cell index, its changes only (controllers
                                                   with a table)
``<P>/controllers/<c>/steps``                      TextLog on both timelines: each step's start, trajectory
                                                   end, settled (or not, WARN) with its final error; the
                                                   failure (ERROR)
``<P>/controllers/<c>/metrics``                    static TextDocument: its results entry and per-step table
``<P>/steps/tolerance_mm``                         Scalars: each step's settle tolerance over its span, 0 at
                                                   every step boundary
``<P>/steps/names``                                TextLog: each step at its start
``<P>/limits/effort``                              static AnyValues: ``joint``, ``effort_limit``, ``unit``
``<P>/limits/effort_ratio``                        Scalars (2 series, both timelines): the ±1 lines of the
                                                   torque view
``<P>/about_world``                                static TextDocument (markdown): the world the run used
``<P>/world/<c>/robot/<b>``                        Transform3D X_WB at the scene rate (static for bodies
                                                   welded to the world); children ``visual_<i>``: static X_BG
                                                   + the shape
``<P>/world/<c>/part``                             Transform3D of the part's centre of mass (grasp pose until
                                                   the grasp, carried until the release) + static shape
``<P>/world/<c>/tool_path/actual``                 static LineStrips3D: the tool-point path (100 Hz points)
``<P>/world/<c>/tool_point/actual``                Points3D at the scene rate: the moving tool point
``<P>/world/plan/tool_path``                       static LineStrips3D: the desired tool-point path, once per
                                                   run (100 Hz points)
``<P>/world/plan/tool_point``                      Points3D at the scene rate: the desired tool point
``<P>/world/fixture``                              static Transform3D + Boxes3D: the block with the hole at the
                                                   place target
``/summary/cycle_vs_precision``                    static EncodedImage: report.md's cycle-time-versus-precision
                                                   plot (PNG)
``/summary/table``                                 static TextDocument: report.md's definitions, results,
                                                   saturation, run conditions and per-step tables
=================================================  ===========================================================

A learning controller that ran more than one cycle (``run --cycles N``) is recorded as two controllers,
``<c>/cycle_1`` (its first cycle) and ``<c>/cycle_<N>`` (its last), each with every entity above
(:func:`~csm_pipeline.recording.run.cycle_entries`).

``q_actual``, ``tool_error_mm`` and ``effort_ratio`` have one extra NaN row wherever a controller waits for a
slower one (the plot breaks there). The 3D scene's poses are logged at ``scene_rate_hz`` (default 30 Hz, video
rate: they are the forward kinematics of ``q_actual``, which is stored at every tick), the static tool paths at
100 Hz points, the time series at every tick. The default blueprint (:mod:`.blueprint`, sent into the file with
``send_blueprint`` at close as the application's default and active blueprint) shows five views.
"""

from csm_pipeline.io.run_store import RECORDING_FILE
from csm_pipeline.recording.reader import RecordingContents, read_recording
from csm_pipeline.recording.run import ALIGNED_TIMELINE, TIMELINE, speed_prefix
from csm_pipeline.recording.stream import (
    DEFAULT_VIEWER_URL,
    Recording,
    RecordingError,
    check_viewer_url,
    open_recording,
    print_warning,
    record_run,
    record_sweep,
)

__all__ = [
    "DEFAULT_VIEWER_URL",
    "RECORDING_FILE",
    "ALIGNED_TIMELINE",
    "TIMELINE",
    "Recording",
    "RecordingContents",
    "RecordingError",
    "check_viewer_url",
    "open_recording",
    "print_warning",
    "read_recording",
    "record_run",
    "record_sweep",
    "speed_prefix",
]
