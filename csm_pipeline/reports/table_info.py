"""``csm-pipeline table build`` and ``table info``: build or find a table, and describe it.

The description is the accounting of :mod:`csm_pipeline.table.accounting` plus the table's accuracy per
lookup mode against Drake's exact inverse dynamics, and the error each narrower storage dtype would add.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from csm_pipeline.errors import TableFileError
from csm_pipeline.io.table_store import (
    cache_path,
    check_new_table_file,
    load_or_build,
    load_table,
    names_table_file,
    read_table_header,
    robot_source,
    save_table,
)
from csm_pipeline.progress import Progress
from csm_pipeline.robots import Robot, load_robot
from csm_pipeline.table import (
    ConfigurationSpaceTable,
    TableRequest,
    build_table,
    checked_cell_budget,
    designed_request,
)
from csm_pipeline.table.accounting import accounting, accuracy


@dataclass(frozen=True)
class TableChoice:
    """A robot's table as the table commands name it: ``levels`` as ``--levels`` text (``M`` or
    ``M,JOINT=M,...``; None: the table a run uses by default, :func:`~csm_pipeline.table.designed_request`), the
    storage dtype, the pruning threshold (N·m, None: none) and the default design's cell budget (``--table-cells``;
    None: the default one)."""

    levels: str | None = None
    dtype: str = "float64"
    prune_threshold: float | None = None
    table_cells: int | None = None

    def request(self, robot: Robot) -> TableRequest:
        """The table request for ``robot``, validated."""
        budget = checked_cell_budget(self.table_cells, "table", self.levels is not None)
        if self.levels is None:
            request = designed_request(robot, budget, dtype=self.dtype, prune_threshold=self.prune_threshold)
        else:
            request = TableRequest.from_text(self.levels, self.dtype, self.prune_threshold)
        return request.validated(robot.spec.joint_names)


def describe(table: ConfigurationSpaceTable, robot: Robot, path: Path | None) -> dict:
    info = accounting(table)
    info["file"] = str(path) if path is not None else None
    info["model_sha256"] = table.metadata.model_sha256
    info["accuracy"] = accuracy(table, robot)
    info["dtype_added_rel_rms"] = dict(table.metadata.dtype_added_rel_rms)
    return info


def build_table_file(
    robot_name: str,
    choice: TableChoice,
    *,
    out: Path | None,
    use_cache: bool,
    jobs: int | None,
    progress: Progress | None,
) -> dict:
    """Build afresh; save to ``out`` (a new ``.npz`` file: checked before building, and never written over if
    one appears while the table is built) and/or the cache; describe the result."""
    if out is not None:
        check_new_table_file(out)
    robot = load_robot(robot_name)
    request = choice.request(robot)
    table = build_table(robot, request, jobs=jobs, progress=progress)
    written = None
    for path in ([out] if out is not None else []) + ([cache_path(robot, request)] if use_cache else []):
        save_table(table, path, robot_source(robot), replace=path != out)  # a file that appeared meanwhile stays
        written = written or path
    return describe(table, robot, written)


def table_info(
    robot_or_file: str,
    choice: TableChoice,
    *,
    use_cache: bool,
    jobs: int | None,
    progress: Progress | None,
    on_rebuild: Callable[[TableFileError], None] | None = None,
) -> dict:
    """Describe a table file (``.npz``, read as it is: ``choice`` is not used) or the table of a robot that
    ``choice`` names (from the cache, built if missing)."""
    path = Path(robot_or_file)
    if names_table_file(path):
        robot = load_robot(read_table_header(path)["robot_source"])
        return describe(load_table(path, robot), robot, path)
    robot = load_robot(robot_or_file)
    request = choice.request(robot)
    table = load_or_build(robot, request, use_cache=use_cache, jobs=jobs, progress=progress, on_rebuild=on_rebuild)
    return describe(table, robot, cache_path(robot, request) if use_cache else None)


def format_table_info(info: dict) -> str:
    stages = info["coefficients_per_cell"]
    lines = [
        f"robot {info['robot']} (n = {info['n']}), model {info['model_sha256'][:16]}",
        f"table dimensions: {', '.join(info['table_dims']) or '(none)'}; levels {info['levels']}; "
        f"{info['cells']} cells" + (f"; held at home: {', '.join(info['held_joints'])}" if info["held_joints"] else ""),
    ]
    for part in info["tables"]:
        lines.append(
            f"  {part['name']:>3}: dims {', '.join(part['dims']) or '-'}, levels {part['levels']}, "
            f"{part['cells']} cells x {part['stored_coefficients']} coefficients = {part['words']} words"
        )
    lines += [
        "coefficients per cell: "
        + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in stages.items())
        + f" (paper's formula (1/4)n^3+(5/4)n^2+(3/2)n = {info['paper_formula_coefficients']:g})",
        f"storage: {info['words']} words, {info['bytes']} bytes as {info['dtype']}",
        f"operations per evaluation: {info['ops_per_eval']} multiply-adds (paper's bound n^3+3n^2 = "
        f"{info['paper_ops_per_eval']})",
    ]
    if info.get("payload"):
        held = info["payload_coefficients_per_cell"]
        lines.append(
            f"payload terms ({', '.join(info['payload_parameters'])}, in {info['payload_frame']}): "
            f"dims {', '.join(info['payload_table_dims']) or '(none)'}; {info['payload_cells']} cells; "
            "coefficients per cell: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in held.items())
        )
        lines.append(f"payload storage: {info['payload_words']} words, {info['payload_bytes']} bytes")
    else:
        lines.append("payload terms: none")
    if info["prune_threshold"] is not None:
        lines.append(
            f"pruning at {info['prune_threshold']:g} N·m: {info['pruned']} coefficients dropped, largest "
            f"contribution dropped {info['pruned_max_contribution']:.3g} N·m"
        )
    lines.append("accuracy vs Drake's exact inverse dynamics (relative to per-joint RMS torque):")
    for mode, err in info["accuracy"].items():
        lines.append(f"  {mode:>11}: rms {err['rel_rms']:.3e}, max {err['rel_max']:.3e}")
    lines.append(
        "error each storage dtype adds to the float64 coefficients (relative RMS torque, nearest): "
        + ", ".join(f"{dtype} {err:.2e}" for dtype, err in info["dtype_added_rel_rms"].items())
        + f" (this table: {info['dtype']})"
    )
    if info["file"]:
        lines.append(f"file: {info['file']}")
    return "\n".join(lines)
