"""A plan's own curves against the planners' (SciPy, TOPP-RA), and the plan cache: a plan read back is the
plan written, to the bit; a damaged file is planned again; a warm run needs no planner."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import toppra
from scipy.interpolate import CubicSpline

from csm_pipeline.io import plan_store
from csm_pipeline.io.plan_store import PlanFileError, load_or_plan, load_plan, save_plan
from csm_pipeline.planning.curves import ConstantAccelerationTiming, PiecewiseCubic
from csm_pipeline.planning.plan import Event, FineSegment, GrossSegment
from csm_pipeline.planning.planner import plan_task


@pytest.mark.parametrize("seed, knots", [(0, 2), (1, 3), (2, 9)])
def test_piecewise_cubic_is_scipys_spline(seed, knots):
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.uniform(0.1, 1.0, knots)) - 0.5
    y = rng.normal(size=(knots, 4))
    spline = CubicSpline(x, y, bc_type="not-a-knot")
    curve = PiecewiseCubic.from_spline(spline)
    s = np.concatenate([np.linspace(x[0] - 0.2, x[-1] + 0.2, 301), x])  # extrapolated ends and the knots too
    for order in (0, 1, 2):
        np.testing.assert_allclose(curve(s, order), spline(s, order), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(curve(float(x[1]), 1), spline(x[1], 1), rtol=1e-12, atol=1e-12)  # a scalar s


def test_piecewise_cubic_refuses_what_it_is_not():
    with pytest.raises(ValueError, match="order must be 0, 1 or 2"):
        PiecewiseCubic.from_spline(CubicSpline([0.0, 1.0], [[0.0], [1.0]]))(0.5, 3)
    with pytest.raises(ValueError, match=r"coefficients \(4, m, dof\)"):
        PiecewiseCubic.from_spline(CubicSpline([0.0, 1.0, 2.0], [0.0, 1.0, 0.0]))  # a scalar spline


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constant_acceleration_timing_is_toppras(seed):
    """Against TOPP-RA's own ParametrizeConstAccel on the same grid and speeds: durations to the bit, s, ṡ, s̈
    and the joint trajectory through the path to rounding."""
    rng = np.random.default_rng(seed)
    grid = np.linspace(0.0, 1.5, 41)
    speeds = np.concatenate([[0.0], rng.uniform(0.2, 2.0, grid.size - 2), [0.0]])
    waypoints = rng.normal(size=(3, 5))
    path = toppra.SplineInterpolator([0.0, 0.7, 1.5], waypoints)
    theirs = toppra.parametrizer.ParametrizeConstAccel(path, grid, speeds)
    mine = ConstantAccelerationTiming.from_speeds(grid, speeds)
    assert mine.duration_s == theirs.duration
    t = np.linspace(0.0, mine.duration_s, 997)
    s, sd, sdd = mine.at(t)
    ss, vs, us = theirs._eval_params(t)
    np.testing.assert_array_equal(s, ss)
    np.testing.assert_array_equal(sd, vs)
    np.testing.assert_array_equal(sdd, us)
    curve = PiecewiseCubic.from_spline(path.cspl)
    np.testing.assert_allclose(curve(s), theirs(t, 0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(curve(s, 1) * sd[:, None], theirs(t, 1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        curve(s, 2) * (sd**2)[:, None] + curve(s, 1) * sdd[:, None], theirs(t, 2), rtol=1e-12, atol=1e-10
    )


def test_timing_refuses_negative_speeds():
    with pytest.raises(ValueError, match="path speed >= 0"):
        ConstantAccelerationTiming.from_speeds([0.0, 1.0], [0.0, -1.0])


@pytest.fixture(scope="module")
def plan():
    return plan_task("assembly_task", 2.0)


def _models(plan):
    """What the planner gave each move (free or held), to hand back on reading."""
    by_holding = {segment.holding_part: segment.inverse_dynamics for segment in plan.segments}
    return lambda holding: by_holding[holding]


def test_a_plan_read_back_is_the_plan_written(plan, tmp_path):
    path = tmp_path / "plan.npz"
    save_plan(plan, path)
    back = load_plan(path, _models(plan))
    assert {type(s) for s in back.segments} == {GrossSegment, FineSegment} and all(
        isinstance(e, Event) for e in back.events
    )
    assert back.to_dict() == plan.to_dict()  # every duration, target, limit, peak and 100 Hz sample
    t = np.arange(0.0, plan.motion_time_s + 0.5, 1e-3)
    for ours, theirs in zip(back.sample(t), plan.sample(t), strict=True):
        np.testing.assert_array_equal(ours, theirs)  # the trajectories at every control tick, to the bit
    for ours, theirs in zip(back.segments, plan.segments, strict=True):
        assert ours.inverse_dynamics is theirs.inverse_dynamics  # the moves' torque models given back
        assert (ours.name, ours.duration_s, ours.bound_duration_s) == (
            theirs.name,
            theirs.duration_s,
            theirs.bound_duration_s,
        )


@pytest.mark.parametrize("damage", ["truncated", "not_a_zip", "other_format", "wrong_type"])
def test_a_damaged_plan_file_is_refused_and_planned_again(plan, tmp_path, damage):
    path = tmp_path / "plan.npz"
    save_plan(plan, path)
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "not_a_zip":
        path.write_text("hello")
    else:
        with np.load(path) as data:
            arrays = {name: data[name] for name in data.files}
        header = json.loads(str(arrays["plan"]))
        if damage == "other_format":
            header["format"] = plan_store.PLAN_FORMAT + 1
        else:
            header["plan"]["type"] = "Segment"
        arrays["plan"] = np.array(json.dumps(header))
        np.savez(path, **arrays)
    with pytest.raises(PlanFileError, match=str(path)):
        load_plan(path, _models(plan))
    made = []
    again = load_or_plan(path, lambda: made.append(1) or plan, _models(plan))
    assert made == [1] and again is plan
    assert load_plan(path, _models(plan)).to_dict() == plan.to_dict()  # replaced by the whole plan


def test_without_the_cache_nothing_is_read_or_kept(plan, tmp_path):
    path = tmp_path / "plan.npz"
    made = []
    load_or_plan(path, lambda: made.append(1) or plan, _models(plan), use_cache=False)
    assert made == [1] and not path.exists()


def test_a_cache_that_cannot_be_written_still_gives_the_plan(plan, tmp_path):
    (tmp_path / "file").write_text("not a directory")
    path = tmp_path / "file" / "plans" / "plan.npz"  # a file where the cache's directory would be
    assert load_or_plan(path, lambda: plan, _models(plan)) is plan
    assert not path.exists()


def test_the_key_names_everything_the_plan_depends_on():
    base = dict(context="task|digest|model|16|True", gross=2.0, fine=2.0, torque_model="exact")
    keys = {plan_store.plan_key(**base)}
    for change in (
        dict(context="task|other|model|16|True"),
        dict(gross=2.5),
        dict(fine=1.0),
        dict(torque_model="table"),
    ):
        keys.add(plan_store.plan_key(**(base | change)))
    assert len(keys) == 5 and plan_store.plan_key(**base) in keys


WARM_RUN = """
import sys
from csm_pipeline.study.requests import RunRequest
from csm_pipeline.study.run import run_experiment
request = RunRequest("assembly_task", 2.0, world="ideal", controllers=("pd",))
first = run_experiment(request, jobs=1).result
assert "toppra" in sys.modules, "a cold cache plans"
for name in [m for m in sys.modules if m == "toppra" or m.startswith(("toppra.", "scipy"))]:
    del sys.modules[name]
import csm_pipeline.study.jobs as jobs
jobs._PLANS = jobs._Recent(8)  # forget the plan this process holds: the next run reads the cache
second = run_experiment(request, jobs=1).result
assert "toppra" not in sys.modules and not any(m.startswith("scipy") for m in sys.modules), "a warm cache plans"
assert first == second, "the cached plan runs as the fresh one"
print("ok")
"""


def test_a_warm_run_reads_the_plan_and_needs_no_planner(tmp_path, isolated_cache):
    """In a process of its own, with a plan cache of its own (the session's tables): the first run plans (and
    imports TOPP-RA), the second reads the plan file, imports neither TOPP-RA nor SciPy, and gives the same
    results."""
    (tmp_path / "cache" / "csm-pipeline").mkdir(parents=True)
    tables = isolated_cache / "csm-pipeline" / "tables"
    tables.mkdir(parents=True, exist_ok=True)
    (tmp_path / "cache" / "csm-pipeline" / "tables").symlink_to(tables)
    env = os.environ | {"XDG_CACHE_HOME": str(tmp_path / "cache")}
    done = subprocess.run(
        [sys.executable, "-c", WARM_RUN], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
    assert len(list((tmp_path / "cache" / "csm-pipeline" / "plans").glob("assembly_task-*.npz"))) == 1


def test_a_jobs_plan_is_kept_only_with_the_cache(monkeypatch):
    """The jobs' planner: with the cache on, the first call plans and keeps the plan, the next reads it (the
    planner is not called); with it off (``--no-cache``) nothing is read or kept."""
    from csm_pipeline.planning import planner
    from csm_pipeline.robots import load_robot
    from csm_pipeline.study import jobs
    from csm_pipeline.tasks import load_task

    task = load_task("assembly_task")
    robot = load_robot(task.robot)
    plans = plan_store.default_cache_dir()

    def kept() -> set:
        return set(plans.glob(f"{task.name}-*.npz")) if plans.exists() else set()

    before = kept()
    off = jobs.JobContext("plan-store-test|off", task, {}, "", plan_cache=False)
    jobs._cached_plan(off, robot, None, 1.7, 1.7, "exact")
    assert kept() == before
    on = jobs.JobContext("plan-store-test|on", task, {}, "", plan_cache=True)
    made = jobs._cached_plan(on, robot, None, 1.7, 1.7, "exact")
    assert len(kept() - before) == 1

    def no_planning(*args, **kwargs):
        raise AssertionError("planned although the plan was kept")

    monkeypatch.setattr(planner, "plan_task", no_planning)
    assert jobs._cached_plan(on, robot, None, 1.7, 1.7, "exact").to_dict() == made.to_dict()
