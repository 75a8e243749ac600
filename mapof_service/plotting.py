"""Figures like the seed paper's (Figs. 3, 5, 6): obstacles, circles, paths, switch points.

matplotlib is imported lazily (it is an optional extra and slow to import on a Pi) and always
with the non-interactive Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mapof_service.core.geometry import Obstacle, Vec2


def new_axes(title: str) -> tuple[Any, Any]:
    """Create a figure and equal-aspect axes in metres; returns (figure, axes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(9, 6), dpi=110)
    axes.set_title(title)
    axes.set_xlabel("east x [m]")
    axes.set_ylabel("north y [m]")
    axes.set_aspect("equal", adjustable="datalim")
    axes.grid(True, linewidth=0.3)
    return figure, axes


def draw_obstacles(
    axes: Any, obstacles: Sequence[Obstacle], r_m: float, r_d: float, *, label: bool = True
) -> None:
    """Draw each obstacle with its security (r_m) and detection (r_d) circles, dotted."""
    from matplotlib.patches import Circle

    for index, (x, y, radius) in enumerate(obstacles):
        first = label and index == 0
        axes.plot(x, y, "kx", markersize=8, label="obstacle" if first else None)
        axes.add_patch(
            Circle((x, y), r_m + radius, fill=False, linestyle=":", color="red",
                   label="security radius r_m" if first else None)
        )
        axes.add_patch(
            Circle((x, y), r_d + radius, fill=False, linestyle=":", color="orange",
                   label="detection radius r_d" if first else None)
        )


def draw_path(
    axes: Any,
    trajectory: Sequence[Vec2],
    switch_points: Sequence[Vec2],
    label: str,
    *,
    show_switch_label: bool = False,
) -> None:
    """Draw a flown path, its start, and its force-switch points as black dots."""
    xs = [p[0] for p in trajectory]
    ys = [p[1] for p in trajectory]
    (line,) = axes.plot(xs, ys, linewidth=1.6, label=label)
    axes.plot(xs[0], ys[0], "o", color=line.get_color(), markersize=6)
    if switch_points:
        axes.plot(
            [p[0] for p in switch_points],
            [p[1] for p in switch_points],
            "k.",
            markersize=8,
            label="force switch" if show_switch_label else None,
        )


def draw_goal(axes: Any, goal: Vec2, *, label: str = "goal") -> None:
    """Mark a goal with a star."""
    axes.plot(goal[0], goal[1], "*", color="green", markersize=14, label=label)


def save(figure: Any, axes: Any, path: Path) -> None:
    """Add the legend and write the figure to ``path`` (PNG), creating folders as needed."""
    import matplotlib.pyplot as plt

    axes.legend(loc="best", fontsize=8)
    axes.autoscale_view()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, bbox_inches="tight")
    plt.close(figure)
