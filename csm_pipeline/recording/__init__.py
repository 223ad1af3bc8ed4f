"""Rerun recordings of runs and sweeps: the only code that imports ``rerun``.

Usage (``run``)::

    from csm_pipeline.recording import RECORDING_FILE, record_run
    record_run(outcome, run_dir / RECORDING_FILE, spawn=spawn, connect_url=connect, warn=warn)

Usage (``sweep``)::

    from csm_pipeline import sweep
    runs = outcome.run_results                          # or sweep.collect(directory)
    record_sweep(runs, sweep.logs(directory, runs), directory / RECORDING_FILE, spawn=..., connect_url=..., warn=...)

or, incrementally, ``with open_recording(path, ...) as rec: rec.log_run(results, logs, sweep=True)`` per speed.

The file is always written (atomically, see :mod:`.stream`); viewers are optional and a viewer that cannot
be reached costs one warning. Everything is logged column by column (``send_columns``) after a run has been
simulated; static things (geometry, styles, paths, metrics) are logged once each.

Timelines
---------
``sim_time``: simulation time (a duration timeline, s), each run from 0. ``aligned_time``: the step-aligned time
(:mod:`.alignment`): every controller's step k starts at the same instant, the step lasting as long as its
slowest controller took, so the same motion of every controller is drawn one over the other (the default
blueprint's timeline). What the default views show is on both timelines; joint positions and table cells on
``sim_time`` only.

Entity layout
-------------
``<P>`` is empty for ``run`` and ``/speed_<s>`` (``%g``: ``/speed_2``, ``/speed_0.5``) for each run of a
sweep; ``<c>`` a controller (``csm``, ``pd``, ``stanford``, ``computed-torque``, ``pd-max``, ``csm-1978``);
``<b>`` a body name of its model. One entity per controller and quantity, one series per joint (``Scalars``
with a batch of n scalars per row, in the robot's joint order); rows are control ticks (1 kHz) unless said
otherwise; nothing derived from another entity is stored twice.

=================================================  ===========================================================
``<P>/controllers/<c>/q_actual``                   Scalars (n series): the true joint positions (rad or m)
``<P>/controllers/<c>/q_desired``                  Scalars (n series): the setpoints; a held setpoint only at
                                                   the first and last tick it is held (hold each row until the
                                                   next to get every tick)
``<P>/controllers/<c>/effort_ratio``               Scalars (n series): commanded torque / effort limit; the
                                                   applied torque is this clipped to [-1, 1] times the limit
``<P>/controllers/<c>/tool_error_mm``              Scalars: |p_actual − p_desired| of the tool point (mm)
``<P>/controllers/<c>/cell``                       Scalars: table cell index, its changes only (controllers
                                                   with a table)
``<P>/controllers/<c>/steps``                      TextLog: each step's start, trajectory end, settled (or
                                                   not, WARN) with its final error; the failure (ERROR)
``<P>/controllers/<c>/metrics``                    static TextDocument: its results entry and per-step table
``<P>/steps/tolerance_mm``                         Scalars on ``aligned_time``: each step's settle tolerance
                                                   over its span, 0 at every step boundary
``<P>/steps/names``                                TextLog on ``aligned_time``: each step at its start
``<P>/limits/effort``                              static AnyValues: ``joint``, ``effort_limit``, ``unit``
``<P>/limits/effort_ratio``                        Scalars (2 series): the ±1 lines of the torque view
``<P>/about_world``                                static TextDocument (markdown): the world the run used
``<P>/world/<c>/robot/<b>``                        Transform3D X_WB at 100 Hz (static for bodies welded to the
                                                   world); children ``visual_<i>``: static X_BG + the shape
``<P>/world/<c>/part``                             Transform3D of the part's centre of mass (grasp pose until
                                                   the grasp, carried until the release) + static shape
``<P>/world/<c>/tool_path/{desired,actual}``       static LineStrips3D: the tool-point path (100 Hz points)
``<P>/world/<c>/tool_point/{desired,actual}``      Points3D at 100 Hz: the moving tool point
``<P>/world/fixture``                              static Transform3D + Boxes3D: the block with the hole at the
                                                   place target
``/summary/cycle_vs_precision``                    static EncodedImage: report.md's cycle-time-versus-precision
                                                   plot (PNG)
``/summary/table``                                 static TextDocument: report.md's definitions, results,
                                                   saturation, run conditions and per-step tables
=================================================  ===========================================================

On ``aligned_time``, ``tool_error_mm`` and ``effort_ratio`` have one extra NaN row wherever a controller waits
for a slower one (the plot breaks there); those rows are not on ``sim_time``. The 3D scene is logged at
``scene_rate_hz`` (default 100 Hz), the time series at every tick. The default blueprint
(:mod:`.blueprint`, sent into the file with ``send_blueprint`` at close as the application's default and
active blueprint) shows five views.
"""

from csm_pipeline.recording.reader import RecordingContents, read_recording
from csm_pipeline.recording.run import ALIGNED_TIMELINE, TIMELINE, speed_prefix
from csm_pipeline.recording.stream import (
    DEFAULT_VIEWER_URL,
    RECORDING_FILE,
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
