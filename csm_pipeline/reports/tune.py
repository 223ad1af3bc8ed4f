"""What ``tune`` prints and writes: the answer per controller, the method, and the plot of every run made
(no file I/O here)."""

from __future__ import annotations

from csm_pipeline.reports.documents import precision_figure, precision_plot_png


def tune_rows(summary: dict) -> list[tuple[str, ...]]:
    rows = [
        (
            "controller",
            "met",
            "bandwidth",
            "gross",
            "fine",
            "cycle_s",
            "cycles/h",
            "fine_max_mm",
            "limited_by",
            "runs",
            "at_max_speed",
        )
    ]
    for name, entry in summary["controllers"].items():
        if entry["met"]:
            rows.append(
                (
                    name,
                    "yes",
                    entry["bandwidth"],
                    f"{entry['gross_speed']:.3g}",
                    f"{entry['fine_speed']:.3g}",
                    f"{entry['cycle_time_s']:.3f}",
                    f"{entry['cycles_per_hour']:.0f}",
                    f"{entry['fine_max_error_mm']:.3f}",
                    entry["limiting_step"] or "–",
                    str(entry["runs"]),
                    "yes" if entry["hit_max_speed"] else "no",
                )
            )
        else:
            best = entry["best_fine_max_error_mm"]
            rows.append(
                (
                    name,
                    "NO",
                    "–",
                    "–",
                    "–",
                    "–",
                    "–",
                    "–" if best is None else f">={best:.3f}",
                    entry.get("limiting_step") or "–",
                    str(entry["runs"]),
                    "–",
                )
            )
    return rows


def throughput_gain_line(summary: dict) -> str:
    """csm's throughput gain over each other controller that met the precision ("": none to compare)."""
    gains = summary["csm_throughput_gain"]
    return "csm's throughput gain: " + ", ".join(f"{name} {gain:.2f}x" for name, gain in gains.items()) if gains else ""


def tune_markdown(summary: dict) -> str:
    lines = [
        f"# Fastest cycle of {summary['task']} on {summary['robot']} at {summary['precision_mm']:g} mm",
        "",
        f"World: {summary['world']}. A run is **ok** when every move is in position (by the controller's reading) "
        f"and the fine moves track within {summary['precision_mm']:g} mm (max tool-point error); speed factors up to "
        f"{summary['max_speed']:g}. *Limited by*: the fine move whose tracking error is the largest (the one that "
        "sets how fast the fine moves may run); for a controller that never meets the precision, the smallest "
        "fine-move error any passing run reached.",
        "",
        f"Method: {summary['method']}.",
        "",
        *(
            [
                f"Cycles: every run repeats the cycle {summary['cycles']} times in its world; a learning "
                "controller's figures are its last cycle's (the learned cell), any other's are the same every "
                "cycle.",
                "",
            ]
            if summary.get("cycles", 1) > 1
            else []
        ),
        *(
            [
                f"Monte Carlo: every figure below is a 95th percentile over {summary['model_error_samples']} seeded "
                "worlds (what the controller achieves on at least 95 % of the arms; nearest rank); the answer must "
                "pass within the precision on at least 95 % of them.",
                "",
            ]
            if summary.get("model_error_samples")
            else []
        ),
        "Settle tolerances used (a move a fine move follows settles within "
        f"{summary['fine_entry_fraction']:g} × the precision, or its own tolerance if tighter): "
        + ", ".join(
            f"{t['step']} {t['tolerance_mm']:g} mm"
            + (f" (task: {t['task_tolerance_mm']:g})" if t["tolerance_mm"] != t["task_tolerance_mm"] else "")
            for t in summary["settle_tolerances"]
        )
        + ".",
        "",
        "| controller | bandwidth | gross speed | fine speed | cycle (s) | cycles/h | fine max (mm) | limited by "
        "| runs | at max speed |",
        "|---|---|---:|---:|---:|---:|---:|---|---:|:---:|",
    ]
    for name, entry in summary["controllers"].items():
        if entry["met"]:
            lines.append(
                f"| {name} | {entry['bandwidth']} | {entry['gross_speed']:.3g} | {entry['fine_speed']:.3g} | "
                f"{entry['cycle_time_s']:.3f} | "
                f"{entry['cycles_per_hour']:.0f} | {entry['fine_max_error_mm']:.3f} | "
                f"{entry['limiting_step'] or '–'} | {entry['runs']} | {'yes' if entry['hit_max_speed'] else 'no'} |"
            )
        else:
            best = entry["best_fine_max_error_mm"]
            lines.append(
                f"| {name} | – | – | – | – | never ok | {'–' if best is None else f'≥ {best:.3f}'} | "
                f"{entry.get('limiting_step') or '–'} | {entry['runs']} | – |"
            )
    lines += ["", "Per candidate bandwidth, the shortest ok cycle of its bracket (the best one is refined):", ""]
    for name, entry in summary["controllers"].items():
        lines.append(
            f"- {name}: "
            + ", ".join(
                f"{b} " + (f"{c['cycle_time_s']:.3f} s" if c["met"] else "never ok")
                for b, c in entry["bandwidths"].items()
            )
        )
    unmet = [f"{name}: {entry['reason']}" for name, entry in summary["controllers"].items() if not entry["met"]]
    if unmet:
        lines += ["", *(f"- {line}" for line in unmet)]
    if summary["csm_throughput_gain"]:
        lines += [
            "",
            "CSM's throughput at this precision over: "
            + ", ".join(f"{name} {gain:.2f}×" for name, gain in summary["csm_throughput_gain"].items())
            + ".",
        ]
    return "\n".join(lines) + "\n"


def frontier(runs: list[dict]) -> list[tuple[float, float]]:
    """The (cycle time, fine error) points no other passing run beats in both, sorted by cycle time."""
    points = sorted(
        (r["cycle_time_s"], r["fine_max_error_mm"]) for r in runs if r["passed"] and r["fine_max_error_mm"] is not None
    )
    out, best = [], float("inf")
    for cycle, error in points:
        if error < best:
            out.append((cycle, error))
            best = error
    return out


def tune_plot_png(summary: dict) -> bytes:
    figure, axes = precision_figure()
    for name, entry in summary["controllers"].items():
        runs = [r for r in entry["search_runs"] if r["fine_max_error_mm"] is not None]
        if not runs:
            continue
        passed = [r for r in runs if r["passed"]]
        failed = [r for r in runs if not r["passed"]]
        (line,) = axes.plot(
            [c for c, _ in frontier(runs)],
            [e for _, e in frontier(runs)],
            drawstyle="steps-post",
            label=f"{name} (frontier)",
        )
        color = line.get_color()
        axes.scatter([r["cycle_time_s"] for r in passed], [r["fine_max_error_mm"] for r in passed], color=color, s=14)
        axes.scatter(
            [r["cycle_time_s"] for r in failed],
            [r["fine_max_error_mm"] for r in failed],
            color=color,
            s=14,
            marker="x",
            alpha=0.6,
        )
        if entry["met"]:
            axes.scatter(
                [entry["cycle_time_s"]],
                [entry["fine_max_error_mm"]],
                color=color,
                s=80,
                marker="*",
                edgecolors="black",
                zorder=5,
            )
    axes.axhline(
        summary["precision_mm"],
        color="black",
        linestyle="--",
        linewidth=1,
        label=f"precision {summary['precision_mm']:g} mm",
    )
    return precision_plot_png(figure, axes, f"{summary['task']}: every tune run (x: did not settle; star: the answer)")
