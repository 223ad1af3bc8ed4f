"""The report documents of a run or sweep, rendered from :func:`~.throughput.summary` (no file I/O here).

* ``report.md`` — task, robot, table accounting; per speed × controller: cycle time, cycles/hour, fine
  max/RMS error, place error, pass/fail at the task's tolerance; best throughput per controller; CSM's gain
  over pd and stanford at equal precision; the torque-limited time-optimal bound.
* ``report.json`` — the summary itself (keys: task, robot, table, servo, speeds, rows, best_throughput,
  csm_gain_at_equal_precision, throughput_at_precision, csm_gain_at_precision, time_optimal_bound_s,
  torque_floor_s, tolerances_mm).
* ``metrics.csv`` — one row per speed × controller (the ``rows`` of the summary).
* ``cycle_time_vs_precision.png`` — one curve per controller across speeds: fine-move max tracking error
  (mm) against cycle time (s), the fine moves' tolerances as lines; bold labels mark passing runs.
"""

from __future__ import annotations

import csv
import io

from csm_pipeline.reports.world import payload_line, world_lines

CSV_COLUMNS = ("speed", "gross_speed", "fine_speed", "controller", "cycle_time_s", "cycles_per_hour", "fine_max_error_mm", "fine_rms_error_mm",
               "place_error_mm", "success", "meets_tolerance")


def _num(value, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec)


def markdown(summary: dict) -> str:
    table = summary["table"]
    stages = table["coefficients_per_cell"]
    lines = [
        f"# {summary['task']} on {summary['robot']}",
        "",
        f"Speeds {', '.join(f'{s:g}' for s in summary['speeds'])}. Fine-move tolerances (mm): "
        + ", ".join(f"{name} {tol:g}" for name, tol in summary["tolerances_mm"].items()) + ".",
        "A run **passes** when every move settles within the task's tolerance for it before the 2 s timeout (the "
        "waits count in the cycle time); fine-move tracking precision is compared at fixed levels further down.",
        payload_line(summary.get("payload")),
        "",
        "## Configuration-space table",
        "",
        f"- dimensions: {', '.join(table['table_dims'])}; levels {table['levels']}; {table['cells']} cells",
        f"- coefficients per cell: {stages['nominal']} nominal, {stages['after_symmetry']} after symmetry, "
        f"{stages['after_zeros']} after zeros, {stages['after_duplicates']} after duplicates, "
        f"{stages['after_pruning']} stored",
        f"- storage: {table['words']} words, {table['bytes']} bytes",
    ]
    if table.get("payload"):
        held = table["payload_coefficients_per_cell"]
        lines.append(f"- payload terms (G, J, C_i per inertial parameter of a held part): dimensions "
                     f"{', '.join(table['payload_table_dims'])}; {held['after_symmetry']} coefficients per cell after "
                     f"symmetry, {held['after_pruning']} stored; {table['payload_words']} words, "
                     f"{table['payload_bytes']} bytes")
    lines += world_lines(summary)
    lines += ["", "## Cycle time and precision", "",
              "| speed | gross / fine | controller | cycle (s) | cycles/h | fine max (mm) | fine RMS (mm) | place (mm) | pass |",
              "|---:|---:|---|---:|---:|---:|---:|---:|:---:|"]
    for row in summary["rows"]:
        verdict = "pass" if row["meets_tolerance"] else ("fail" if row["success"] else "FAILED RUN")
        lines.append(f"| {row['speed']:g} | {row['gross_speed']:g} / {row['fine_speed']:g} | {row['controller']} | "
                     f"{row['cycle_time_s']:.3f} | {row['cycles_per_hour']:.0f} | "
                     f"{_num(row['fine_max_error_mm'])} | {_num(row['fine_rms_error_mm'])} | {_num(row['place_error_mm'])} | {verdict} |")
    lines += ["", "## Where the cycle goes", "",
              "Shares of each cycle: fine motion, gross motion, dwells (gripper), settling after the moves.", "",
              "| speed | controller | fine | gross | dwell | settle |", "|---:|---|---:|---:|---:|---:|"]
    for row in summary["rows"]:
        share = row.get("composition")
        if share:
            lines.append(f"| {row['speed']:g} | {row['controller']} | {share['fine']:.0%} | {share['gross']:.0%} | "
                         f"{share['dwell']:.0%} | {share['settle']:.0%} |")
    lines += ["", "## Best throughput within tolerance", "", "| controller | speed | cycles/h | cycle (s) | fine max (mm) |",
              "|---|---:|---:|---:|---:|"]
    for name, best in summary["best_throughput"].items():
        if best is None:
            lines.append(f"| {name} | – | never within tolerance | – | – |")
        else:
            lines.append(f"| {name} | {best['speed']:g} | {best['cycles_per_hour']:.0f} | {best['cycle_time_s']:.3f} | "
                         f"{_num(best['fine_max_error_mm'])} |")
    lines += ["", "CSM throughput gain at equal precision (best passing cycles/h of csm ÷ that of the other):", ""]
    for other, gain in summary["csm_gain_at_equal_precision"].items():
        lines.append(f"- over {other}: " + (f"{gain:.2f}×" if gain is not None else
                                            "undefined (one of the two never meets the tolerance)"))
    at_precision = summary["throughput_at_precision"]
    controllers = list(next(iter(at_precision.values())).keys()) if at_precision else []
    lines += ["", "## Throughput at equal precision", "",
              "Best cycles/h of each controller's successful runs whose fine-move max error is within P "
              "(the cycle-time-versus-precision curves read at fixed precisions), and the CSM's gain:", "",
              "| P (mm) | " + " | ".join(controllers) + " | csm ÷ pd | csm ÷ stanford |",
              "|---:|" + "---:|" * (len(controllers) + 2)]
    for level, by_controller in at_precision.items():
        gains = summary["csm_gain_at_precision"].get(level, {})
        cells = [_num(by_controller[name], ".0f") for name in controllers]
        cells += [_num(gains.get(other), ".2f") + ("×" if gains.get(other) is not None else "") for other in ("pd", "stanford")]
        lines.append(f"| {level} | " + " | ".join(cells) + " |")
    lines += ["", "## Torque-limited time-optimal bound", "",
              "Cycle time with every gross move at its torque-limited time-optimal duration, fine moves and dwells "
              "as planned, no settling:", "", "| speed | bound (s) | cycles/h |", "|---:|---:|---:|"]
    for speed, bound in summary["time_optimal_bound_s"].items():
        lines.append(f"| {float(speed):g} | {bound:.3f} | {3600 / bound:.0f} |")
    floor = summary["torque_floor_s"]
    lines += ["", f"Torque floor (every move, fine ones too, at its torque-limited duration, at any speed): "
                  f"{floor:.3f} s, {3600 / floor:.0f} cycles/h."]
    return "\n".join(lines) + "\n"


def metrics_csv(summary: dict) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in summary["rows"]:
        writer.writerow({key: row[key] for key in CSV_COLUMNS})
    return buffer.getvalue()


def precision_figure():
    """A figure and axes for cycle time (x) against fine-move error (y), on the non-interactive backend."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    return pyplot.subplots(figsize=(7.5, 5.0), dpi=120)


def precision_plot_png(figure, axes, title: str) -> bytes:
    """Finish a :func:`precision_figure` (log error axis, labels, grid, legend) and return it as PNG bytes."""
    from matplotlib import pyplot

    axes.set_yscale("log")
    axes.set_xlabel("cycle time (s)")
    axes.set_ylabel("fine-move max tool-point error (mm)")
    axes.set_title(title)
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    pyplot.close(figure)
    return buffer.getvalue()


def cycle_time_plot_png(summary: dict) -> bytes:
    figure, axes = precision_figure()
    controllers = list(dict.fromkeys(row["controller"] for row in summary["rows"]))
    for name in controllers:
        points = [(r["cycle_time_s"], r["fine_max_error_mm"], r["speed"], r["meets_tolerance"])
                  for r in summary["rows"] if r["controller"] == name and r["fine_max_error_mm"] is not None]
        if not points:
            continue
        x, y, speeds, passed = zip(*points, strict=True)
        line, = axes.plot(x, y, marker="o", label=name)
        for xi, yi, s, ok in zip(x, y, speeds, passed, strict=True):
            axes.annotate(f"{s:g}", (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7,
                          color=line.get_color(), fontweight="bold" if ok else "normal")
    for tolerance in sorted(set(summary["tolerances_mm"].values())):
        steps = ", ".join(name for name, value in summary["tolerances_mm"].items() if value == tolerance)
        axes.axhline(tolerance, color="black", linestyle="--", linewidth=1, alpha=0.6,
                     label=f"tolerance {tolerance:g} mm ({steps})")
    return precision_plot_png(figure, axes,
                              f"{summary['task']} on {summary['robot']}: cycle time vs precision (labels: speed)")
