"""The demo's PNG: obstacles with their r_m/r_d circles, every drone's flown path, switch points.

Built on :mod:`mapof_service.plotting` (matplotlib, imported lazily, Agg backend).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from mapof_service.core.geometry import Obstacle
from mapof_service.demo.summary import DroneTrack, FleetSummary


def plot_flight(
    path: Path,
    tracks: Sequence[DroneTrack],
    obstacles: Sequence[Obstacle],
    *,
    r_m: float,
    r_d: float,
    title: str,
    summary: FleetSummary | None = None,
) -> Path:
    """Draw the flown paths of ``tracks`` among ``obstacles`` into ``path`` (PNG); return it."""
    from mapof_service import plotting

    figure, axes = plotting.new_axes(title)
    plotting.draw_obstacles(axes, obstacles, r_m, r_d)
    figures = {d.uav_id: d for d in summary.drones} if summary is not None else {}
    for index, track in enumerate(tracks):
        trajectory = track.path()
        if not trajectory:
            continue
        label = track.uav_id
        found = figures.get(track.uav_id)
        if found is not None:
            label += (
                f" ({found.path_length_m:.1f} m, {found.switches} switches, "
                f"{'arrived' if found.arrived else found.final_state})"
            )
        plotting.draw_path(
            axes, trajectory, track.switch_points(), label, show_switch_label=index == 0
        )
        if track.goal is not None:
            plotting.draw_goal(axes, track.goal, label="goal" if index == 0 else "")
            axes.annotate(track.uav_id, track.goal, textcoords="offset points", xytext=(6, 6))
    if summary is not None:
        _draw_closest_approach(axes, summary)
    plotting.save(figure, axes, path)
    return path


def _draw_closest_approach(axes: object, summary: FleetSummary) -> None:
    # The fleet's closest pair, as a dashed segment: the drones avoided each other there.
    best = min(
        (d for d in summary.drones if d.closest_approach is not None),
        key=lambda d: d.min_separation_m,
        default=None,
    )
    if best is None or best.closest_approach is None:
        return
    own, other = best.closest_approach
    axes.plot(  # type: ignore[attr-defined]
        [own.x, other.x],
        [own.y, other.y],
        "--",
        color="grey",
        linewidth=1.0,
        marker="o",
        markersize=3,
        label=f"closest approach {best.min_separation_m:.2f} m "
        f"({best.uav_id}-{best.nearest_drone})",
    )
