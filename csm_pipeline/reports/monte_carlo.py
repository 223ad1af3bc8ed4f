"""The Monte Carlo reports: ``monte_carlo.md``, the runs' CSV and the figure, from the statistics over the seeds
(:mod:`csm_pipeline.study.statistics`)."""

from __future__ import annotations

import csv
import io

from csm_pipeline.study.statistics import seed_rows

CSV_COLUMNS = (
    "controller",
    "speed",
    "gross_speed",
    "fine_speed",
    "seed",
    "success",
    "cycle_time_s",
    "fine_max_error_mm",
)


def runs_csv(samples: dict[int, list[dict]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(seed_rows(samples))
    return buffer.getvalue()


def _seed(seed: int | None) -> str:
    return "–" if seed is None else str(seed)


def _num(value, spec: str = ".3f") -> str:
    return "not reached" if value is None else format(value, spec)


def markdown(stats: dict) -> str:
    seeds = stats["seeds"]
    lines = [
        f"# Monte Carlo over model error: {stats['task']} on {stats['robot']}",
        "",
        f"World {stats['world']}, model error {stats['model_error']:g}, {len(seeds)} seeded worlds (seeds "
        f"{seeds[0]}–{seeds[-1]}): each seed draws other link masses, inertias and centres of mass, as another "
        "arm of the same nominal model would have; the controllers see only the nominal model.",
        "",
        f"Percentiles: {stats['percentile_method']}. So a 95th percentile is what the controller achieves on at "
        "least 95 % of the arms; *not reached*: it does not pass on that many. *p95 seed*: the seed at the 95th "
        "percentile of the fine error (`run --seed N` reproduces that arm).",
        "",
        "| controller | speed | gross / fine | passed | cycle median (s) | cycle p95 (s) | fine max median (mm) | "
        "fine max p95 (mm) | p95 seed |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for p in stats["points"]:
        lines.append(
            f"| {p['controller']} | {p['speed']:g} | {p['gross_speed']:g} / {p['fine_speed']:g} | "
            f"{p['passed']}/{p['samples']} ({p['success_rate']:.0%}) | {_num(p['cycle_time_s']['median'])} | "
            f"{_num(p['cycle_time_s']['p95'])} | {_num(p['fine_max_error_mm']['median'])} | "
            f"{_num(p['fine_max_error_mm']['p95'])} | {_seed(p['fine_max_error_mm']['p95_seed'])} |"
        )
    lines += [
        "",
        "## Frontier at the 95th percentile",
        "",
        "Per controller, the speeds whose 95th-percentile cycle time and fine error no other speed beats in "
        "both (the cycle-time-versus-precision trade-off that holds on 95 % of arms):",
        "",
    ]
    for name, front in stats["frontier_p95"].items():
        text = (
            ", ".join(
                f"speed {f['speed']:g}: {f['cycle_time_s']:.3f} s at {f['fine_max_error_mm']:.3f} mm" for f in front
            )
            or "none (no speed passes on 95 % of the arms)"
        )
        lines.append(f"- {name}: {text}")
    return "\n".join(lines) + "\n"


def plot_png(stats: dict, samples: dict[int, list[dict]]) -> bytes:
    """``monte_carlo.png``: :func:`plot_figure` as PNG bytes."""
    from csm_pipeline.reports.documents import precision_plot_png

    seeds = stats["seeds"]
    return precision_plot_png(
        *plot_figure(stats, samples),
        f"{stats['task']} on {stats['robot']}: {len(seeds)} "
        f"seeded worlds, model error {stats['model_error']:g} "
        "(labels: speed factor)",
    )


def plot_figure(stats: dict, samples: dict[int, list[dict]]):
    """Precision against cycle time per controller over the seeded worlds: every seed's run a dot (a failed one a
    black cross, where it has an error to place), the median of each speed a hollow marker on a dashed line and
    its 95th percentile a filled one on a solid line (each percentile taken on its own, as in the table; a speed
    whose percentile is not reached is left out of that line). The figure and its axes."""
    from csm_pipeline.reports.documents import FAILED_MARKER, controller_color, precision_figure

    figure, axes = precision_figure()
    rows = seed_rows(samples)
    failed_labelled = False
    for name in dict.fromkeys(p["controller"] for p in stats["points"]):
        color = [c / 255 for c in controller_color(name)]
        mine = [r for r in rows if r["controller"] == name and r["fine_max_error_mm"] is not None]
        passed = [r for r in mine if r["success"]]
        axes.plot(
            [r["cycle_time_s"] for r in passed],
            [r["fine_max_error_mm"] for r in passed],
            marker=".",
            linestyle="none",
            color=color,
            alpha=0.35,
            markersize=5,
        )
        failed = [r for r in mine if not r["success"]]
        if failed:
            axes.plot(
                [r["cycle_time_s"] for r in failed],
                [r["fine_max_error_mm"] for r in failed],
                marker=FAILED_MARKER,
                linestyle="none",
                color="black",
                markersize=6,
                alpha=0.6,
                label=None if failed_labelled else "a seed's run that did not pass",
            )
            failed_labelled = True
        points = [p for p in stats["points"] if p["controller"] == name]
        for statistic, style, fill, label in (
            ("median", "--", "none", f"{name}: median"),
            ("p95", "-", color, f"{name}: 95th percentile"),
        ):
            reached = [
                (p["cycle_time_s"][statistic], p["fine_max_error_mm"][statistic], p["speed"])
                for p in points
                if p["cycle_time_s"][statistic] is not None and p["fine_max_error_mm"][statistic] is not None
            ]
            if not reached:
                continue
            x, y, _ = zip(*reached, strict=True)
            axes.plot(x, y, linestyle=style, marker="o", markerfacecolor=fill, color=color, label=label)
            if statistic == "p95":
                for xi, yi, s in reached:
                    axes.annotate(
                        f"×{s:g}", (xi, yi), textcoords="offset points", xytext=(5, 4), fontsize=7, color=color
                    )
    return figure, axes
