"""The ``identify`` report: identify.md and the validation figure, as bytes (no file I/O).

:func:`identify_documents` is what :func:`csm_pipeline.identification.identify_robot` is given to write beside
identify.json.
"""

from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np

REPORT_FILE = "identify.md"
FIGURE_FILE = "identify_torque.png"
_MODELS = (
    ("datasheet", "datasheet model"),
    ("consistent", "identified model (robot/)"),
    ("identified", "identified base parameters (least squares)"),
)


def _per_joint_row(label: str, values: Mapping, fmt: str) -> str:
    return f"| {label} | " + " | ".join("–" if v is None else format(v, fmt) for v in values.values()) + " |"


def identify_markdown(summary: Mapping) -> str:
    """identify.md of an identify.json summary."""
    world, excitation, names = summary["world"], summary["excitation"], list(summary["joint_torque_sigma"])
    header = "| | " + " | ".join(names) + " |\n|---|" + "---:|" * len(names)
    friction_world = "" if world["profile"] == "ideal" else (f", friction error {world['friction_error']:g}")
    lines = [
        f"# Identification of {summary['robot']}",
        "",
        (
            f"World: **{world['profile']}**, model error {world['model_error']:g}{friction_world}, "
            f"seed {world['seed']}. Run time {summary['run_time_s']:.0f} s."
        ),
        "",
        "## Excitation",
        "",
        (
            f"- {excitation['harmonics']} harmonics of a {excitation['period_s']:g} s period per joint "
            f"(Fourier series), one ramp period then {excitation['periods']} measured, under `pd` at `max` "
            f"({', '.join(f'{w:.0f}' for w in summary['servo']['bandwidth_rad_s'].values())} rad/s)"
        ),
        (
            f"- criterion: {excitation['criterion']}: **{excitation['condition_number']:.3g}** "
            f"(validation trajectory {excitation['validation_condition_number']:.3g}); of the weighted regressor in SI "
            f"units {summary['weighted_condition_number']:.3g}"
        ),
        f"- measured: {summary['measurement']['signals']}; {summary['measurement']['filter']}",
        "",
        "Peak ratios to the limits:",
        "",
        header,
        _per_joint_row("velocity", excitation["velocity_ratio"], ".2f"),
        _per_joint_row("acceleration", excitation["acceleration_ratio"], ".2f"),
        _per_joint_row("datasheet torque", excitation["datasheet_effort_ratio"], ".2f"),
        "",
        "## Torque on the validation trajectory",
        "",
        (
            "Relative RMS error per joint (RMS of measured − predicted over RMS of measured), on a trajectory not used "
            "for fitting; *over joints* is the RMS of the joints' figures."
        ),
        "",
        "| | " + " | ".join(names) + " | over joints |\n|---|" + "---:|" * (len(names) + 1),
    ]
    for key, label in _MODELS:
        error = summary["validation_error"][key]
        lines.append(_per_joint_row(label, error["per_joint"], ".2%")[:-1] + f"| {error['over_joints']:.2%} |")
    lines += [
        "",
        f"The identified model's error is **{summary['error_ratio']:.3f}** × the datasheet model's.",
        "",
        "## Friction",
        "",
        "Found against the world's (known here: the world is a simulator) and the datasheet's.",
        "",
        header,
    ]
    for kind, unit in (("viscous", "N·m·s/rad"), ("coulomb", "N·m")):
        for source in ("identified", "world", "datasheet"):
            lines.append(_per_joint_row(f"{kind} ({unit}), {source}", summary["friction"][kind][source], ".4g"))
    lines += [
        "",
        "## Base parameters",
        "",
        (
            f"{len(summary['base_parameters'])} base parameters (QR with column pivoting), estimated by weighted least "
            f"squares (IDIM-WLS). The consistent model reproduces them within "
            f"{summary['consistent_fit']['max_deviation_sigma']:.3g} standard deviations."
        ),
        "",
        "| base parameter | estimate | σ (%) | world | consistent model |",
        "|---|---:|---:|---:|---:|",
    ]
    for p in summary["base_parameters"]:
        rsd = "–" if p["relative_std_percent"] is None else f"{p['relative_std_percent']:.3g}"
        lines.append(f"| {p['grouping']} | {p['estimate']:.6g} | {rsd} | {p['world']:.6g} | {p['consistent']:.6g} |")
    lines += ["", f"The identified robot: `{summary['robot_description']}` (load it like a shipped robot).", ""]
    return "\n".join(lines)


def torque_figure_png(validation: Mapping[str, np.ndarray], joint_names: list[str]) -> bytes:
    """Measured against predicted torque per joint over the validation period, PNG bytes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = len(joint_names)
    columns = 2 if n > 3 else 1
    rows = -(-n // columns)
    figure = Figure(figsize=(10.0, 2.2 * rows), dpi=100)
    FigureCanvasAgg(figure)
    axes = np.atleast_1d(figure.subplots(rows, columns, sharex=True)).ravel()
    t = validation["t"]
    for k, name in enumerate(joint_names):
        ax = axes[k]
        ax.plot(t, validation["measured"][:, k], color="black", linewidth=1.6, label="measured")
        ax.plot(t, validation["datasheet"][:, k], color="tab:red", linewidth=1.0, label="datasheet model")
        ax.plot(
            t, validation["consistent"][:, k], color="tab:blue", linewidth=1.0, linestyle="--", label="identified model"
        )
        ax.set_ylabel(f"{name} (N·m or N)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[max(n - columns, 0) : n]:
        ax.set_xlabel("time in the validation period (s)", fontsize=8)
    axes[0].legend(fontsize=7, loc="upper right")
    figure.suptitle("Validation trajectory: measured (commanded) torque against the models", fontsize=10)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


def identify_documents(outcome) -> dict[str, bytes]:
    """identify.md and the figure of an :class:`~csm_pipeline.identification.identify.IdentifyOutcome`."""
    names = list(outcome.summary["joint_torque_sigma"])
    return {
        REPORT_FILE: identify_markdown(outcome.summary).encode(),
        FIGURE_FILE: torque_figure_png(outcome.validation, names),
    }
