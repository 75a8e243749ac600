"""``mapof-service plot LOG.jsonl -o out.png``: the flown path like the paper's Figs. 5-6."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

HELP = "Plot a flight log: path, obstacles with r_m/r_d circles, peers, region switch points."

_REGION_COLOURS = {1: "tab:blue", 2: "tab:orange", 3: "tab:green", 4: "tab:red"}


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the command's arguments."""
    parser.add_argument("log", type=Path, help="flight recorder JSONL file")
    parser.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    parser.add_argument("--title", help="figure title (default: the log's name)")


def never_flown_reason(records: list[dict[str, Any]]) -> str:
    """Why a mission log holds no ticks: its last transition's reason (or "no transitions")."""
    transitions = [r for r in records if r.get("type") == "transition"]
    if not transitions:
        return "no transitions recorded"
    last = transitions[-1]
    return f"{last.get('to')}: {last.get('reason', '')}"


def plot_log(records: list[dict[str, Any]], output: Path, title: str) -> int:
    """Draw ``records`` into ``output``; return the number of ticks drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    header = next((r for r in records if r.get("type") == "mission"), None)
    ticks = [r for r in records if r.get("type") == "tick" and r.get("x_m") is not None]
    if not ticks and header is None:
        raise ValueError("the log holds no tick records and no mission header")
    if not ticks:
        # A mission that never flew (e.g. a start refused at arming): draw the set-up and why.
        title = f"{title}\nnot flown: {never_flown_reason(records)}"
    figure, axes = plt.subplots(figsize=(8, 6))
    xs = [t["x_m"] for t in ticks]
    ys = [t["y_m"] for t in ticks]
    if ticks:
        axes.plot(xs, ys, "-", color="black", linewidth=1.2, label="flown path")
    previous = None
    labelled: set[int] = set()
    for tick in ticks:
        sigma = tick.get("sigma")
        if sigma is not None and previous is not None and sigma != previous:
            axes.plot(tick["x_m"], tick["y_m"], "o", color=_REGION_COLOURS.get(sigma, "grey"),
                      markersize=5,
                      label=None if sigma in labelled else f"switch to σ={sigma}")
            labelled.add(sigma)
        if sigma is not None:
            previous = sigma
    if ticks:
        axes.plot(xs[0], ys[0], "s", color="tab:purple", label="start")
    if header is not None:
        r_m, r_d = float(header.get("r_m", 0.0)), float(header.get("r_d", 0.0))
        own = float(header.get("vehicle_radius_m", 0.0))  # the law inflates obstacles by it
        for index, (ox, oy, obstacle_radius) in enumerate(header.get("obstacles") or []):
            radius = obstacle_radius + own
            axes.plot(ox, oy, "x", color="tab:red", label="obstacle" if index == 0 else None)
            axes.add_patch(Circle((ox, oy), r_m + radius, fill=False, color="tab:red",
                                  linestyle="-", label="r_m" if index == 0 else None))
            axes.add_patch(Circle((ox, oy), r_d + radius, fill=False, color="tab:red",
                                  linestyle="--", label="r_d" if index == 0 else None))
        goal = header.get("goal")
        if goal:
            axes.plot(goal[0], goal[1], "*", color="tab:olive", markersize=14, label="goal")
    peer_points = [(p[0], p[1]) for t in ticks for p in t.get("peers") or []]
    if peer_points:
        axes.plot([p[0] for p in peer_points], [p[1] for p in peer_points], ".",
                  color="tab:gray", markersize=2, label="peers")
    axes.set_xlabel("east (m)")
    axes.set_ylabel("north (m)")
    axes.set_aspect("equal", adjustable="datalim")
    axes.grid(True, linewidth=0.3)
    if axes.get_legend_handles_labels()[0]:
        axes.legend(loc="best", fontsize=8)
    axes.set_title(title)
    output.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(output, dpi=120, bbox_inches="tight")
    plt.close(figure)
    return len(ticks)


def run(args: argparse.Namespace) -> int:
    """Exit 0 after writing the PNG (also of a mission never flown), else 2.

    2: an unreadable log, one with neither header nor ticks, or the plot extra missing.
    """
    import sys

    from mapof_service.extras import require_extra
    from mapof_service.mission.recorder import read_records

    if not require_extra("plot", "plot"):
        return 2

    try:
        records = read_records(args.log)
        count = plot_log(records, args.output, args.title or args.log.name)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if count:
        print(f"wrote {args.output} ({count} ticks)")
    else:
        print(f"wrote {args.output} (0 ticks, the mission was not flown: "
              f"{never_flown_reason(records)})")
    return 0
