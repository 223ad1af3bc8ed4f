"""The default table's design under a cell budget: the shipped arms' choice, an identified-like model whose hand
is off its roll axis, and the design's error estimate against the lookup error of the tables it describes."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_usage_error, run_cli

from csm_pipeline.robots import load_robot
from csm_pipeline.shipped import shipped_dir
from csm_pipeline.study.requests import RunRequest, SweepRequest
from csm_pipeline.study.setup import table_request
from csm_pipeline.table import TableRequest, build_table, design_table, designed_request
from csm_pipeline.table.design import coefficient_groups, design_samples, lookup_errors


def off_axis_hand(folder: Path, offset_m: float = 0.02) -> Path:
    """The Stanford arm with its hand's centre of mass ``offset_m`` off the roll axis (the world's model error
    draws offsets of this size; an arm identified on such a world has one): θ6 becomes a weak dimension."""
    shipped = shipped_dir("robots") / "stanford_arm"
    folder.mkdir(parents=True)
    shutil.copy(shipped / "robot.yaml", folder / "robot.yaml")
    urdf = (shipped / "stanford_arm.urdf").read_text()
    moved = urdf.replace('<origin xyz="0 0 0.27854" rpy="0 0 0"/>', f'<origin xyz="{offset_m} 0 0.27854" rpy="0 0 0"/>')
    assert moved != urdf
    (folder / "stanford_arm.urdf").write_text(moved)
    return folder / "robot.yaml"


@pytest.mark.parametrize(
    ("robot", "levels", "held"),
    [("stanford_arm", 16, ()), ("ur5", 16, ("wrist_3_joint",))],
)
def test_the_shipped_arms_default_designs(robot, levels, held):
    """The Stanford arm keeps every joint it depends on at 16 levels; the UR5's ±2π joints at 9 levels over five
    dimensions are coarser than holding the last wrist joint at home and using 16 over four."""
    design = design_table(load_robot(robot), 65536)
    assert (design.levels, design.held_joints) == (levels, held)
    full = design.candidates[0]
    assert full[2] >= design.estimated_error
    if held:
        assert full[1] == 9 and full[2] > 1.5 * design.estimated_error


# at 625 cells 8 levels over three joints (d3 held) beat 5 over four
@pytest.mark.parametrize(("cells", "levels"), [(None, 16), (23**4, 23), (23**4 - 1, 22), (5**4, 8)])
def test_a_run_takes_the_design_of_its_cell_budget(cells, levels):
    robot = load_robot("stanford_arm")
    request = RunRequest("assembly_task", table_cells=cells).validated()
    chosen = table_request(request, robot)
    assert chosen == designed_request(robot, 65536 if cells is None else cells)
    assert chosen.levels == levels
    identity = SweepRequest(request).identity()["run"]
    assert identity.get("table_cells") == cells  # the default is left out, so older directories resume


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("run", "assembly_task", "--levels", "8", "--table-cells", "100"), "run: --table-cells = 100: is the default"),
        (("sweep", "assembly_task", "--table-cells", "1"), "run: --table-cells = 1: must be an integer >= 2"),
        (("table", "info", "stanford_arm", "--levels", "4", "--table-cells", "9"), "table: --table-cells = 9: is the"),
        (("table", "build", "stanford_arm", "--table-cells", "0"), "table: --table-cells = 0: must be an integer"),
    ],
)
def test_a_cell_budget_beside_levels_or_below_two_cells_is_refused(tmp_path, args, message):
    assert_usage_error(run_cli(*args, cwd=tmp_path), message)


def test_a_hand_off_its_axis_is_held_at_home_at_the_default_budget(tmp_path):
    """θ6 moves the coefficients by a few per cent: not worth 9 levels instead of 16 on the other four joints."""
    robot = load_robot(off_axis_hand(tmp_path / "hand"))
    design = design_table(robot, 65536)
    assert "joint6" in {name for c in design.candidates for name in c[0]}  # the dependence found it
    assert (design.levels, design.held_joints) == (16, ("joint6",))
    assert design.candidates[0][1] == 9 and design.candidates[0][2] > design.estimated_error


def test_the_design_error_is_the_built_tables_own_lookup_error(tmp_path):
    """At a small budget, for the full dependence and with θ6 held, the G and M errors the design estimates are the
    lookup errors of the table built that way (its multilinear lookup against Drake at the same samples): the
    estimate interpolates the nodes as the table does, and holds a dropped joint at home as the build does."""
    robot = load_robot(off_axis_hand(tmp_path / "hand"))
    names = robot.spec.joint_names
    q = design_samples(robot, samples=6, seed=3)
    groups = coefficient_groups(robot)
    found = sorted({j for g in groups for j in g.joints})
    assert 5 in found
    for held, levels in (((), 3), ((5,), 4)):
        estimated = lookup_errors(robot, groups, set(held), levels, q)
        request = TableRequest(levels=levels, held_joints=tuple(names[j] for j in held))
        table = build_table(robot, request, jobs=1)
        dims = {names[j] for t in table.tables for j in t.grid.joints}
        assert dims == {names[j] for j in found} - set(request.held_joints)
        lookup = table.lookup("multilinear")
        bare = [lookup.coefficients(row) for row in q]
        exact = {g.name: np.array([g.evaluate(row) for row in q]) for g in groups}
        measured = {"G": np.array([c.G for c in bare]), "M": np.array([c.J for c in bare])}
        for name, values in measured.items():
            error = np.max(np.abs(values - exact[name])) / np.max(np.abs(exact[name]))
            assert error == pytest.approx(estimated[name], rel=1e-6, abs=1e-12), (held, name)
        assert estimated["G"] > 0.0  # a coarse grid: the check compares errors, not zeros


def test_a_held_joint_must_be_a_joint_and_names_its_own_cache_file():
    from csm_pipeline.errors import ConfigError
    from csm_pipeline.io.table_store import cache_path

    robot = load_robot("stanford_arm")
    with pytest.raises(ConfigError, match="held_joints.*wrist"):
        TableRequest(levels=4, held_joints=("wrist",)).validated(robot.spec.joint_names)
    held = TableRequest(levels=4, held_joints=("joint5",))
    assert cache_path(robot, held) != cache_path(robot, TableRequest(levels=4))


def test_the_held_joints_are_kept_in_the_table_file_and_its_summary(tmp_path):
    """A table built with a held joint says so in its metadata, through its file, and in a run's table summary."""
    from csm_pipeline.io.table_store import load_table, save_table
    from csm_pipeline.study.results import TableSummary

    robot = load_robot("stanford_arm")
    table = build_table(robot, TableRequest(levels=2, held_joints=("joint5",), payload=False), jobs=1)
    assert table.metadata.held_joints == ("joint5",)
    assert "joint5" not in {robot.spec.joint_names[j] for t in table.tables for j in t.grid.joints}
    save_table(table, tmp_path / "t.npz", "stanford_arm")
    loaded = load_table(tmp_path / "t.npz", robot)
    assert loaded.metadata.held_joints == ("joint5",)
    assert TableSummary.of(loaded).held_joints == ("joint5",)
