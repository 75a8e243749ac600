"""Exact shortest collision-free path in the plane among circular obstacles.

The shortest path around discs consists of straight segments tangent to the discs and arcs along
their boundaries. We build the tangent graph (start/goal-to-disc tangents, the four bitangents of
every disc pair, the direct start-goal segment, and boundary arcs between consecutive tangent points
of each disc), keep the pieces that enter no disc, and run Dijkstra over it. The result is exact up
to floating point (no sampling of segments; arcs are checked against other discs analytically by
sampling only where discs overlap).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

_EPS = 1e-9


class Disc(NamedTuple):
    """A disc to avoid: centre (metres) and radius (metres)."""

    x_m: float
    y_m: float
    radius_m: float


def _segment_clear(
    ax: float, ay: float, bx: float, by: float, discs: Sequence[Disc], tolerance: float
) -> bool:
    dx = bx - ax
    dy = by - ay
    length_sq = dx * dx + dy * dy
    for cx, cy, radius in discs:
        if length_sq == 0.0:
            t = 0.0
        else:
            t = max(0.0, min(1.0, ((cx - ax) * dx + (cy - ay) * dy) / length_sq))
        qx = ax + t * dx - cx
        qy = ay + t * dy - cy
        limit = radius - tolerance
        if limit > 0.0 and qx * qx + qy * qy < limit * limit:
            return False
    return True


def _segments_clear(
    segments: Sequence[tuple[float, float, float, float, int, int]],
    discs: Sequence[Disc],
    tolerance: float,
) -> list[bool]:
    """``_segment_clear`` for many segments at once (numpy; the same arithmetic)."""
    if not segments:
        return []
    data = np.array([s[:4] for s in segments], dtype=float)
    ax, ay = data[:, 0:1], data[:, 1:2]
    dx, dy = data[:, 2:3] - ax, data[:, 3:4] - ay
    circles = np.array(discs, dtype=float).reshape(-1, 3)
    cx, cy, radius = circles[:, 0], circles[:, 1], circles[:, 2]
    length_sq = dx * dx + dy * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(length_sq == 0.0, 0.0, ((cx - ax) * dx + (cy - ay) * dy) / length_sq)
    t = np.clip(t, 0.0, 1.0)
    qx = ax + t * dx - cx
    qy = ay + t * dy - cy
    limit = radius - tolerance
    blocked = (limit > 0.0) & (qx * qx + qy * qy < limit * limit)
    return [not row for row in blocked.any(axis=1)]


def _point_inside(x: float, y: float, discs: Sequence[Disc], tolerance: float) -> bool:
    for cx, cy, radius in discs:
        limit = radius - tolerance
        if limit > 0.0 and (x - cx) ** 2 + (y - cy) ** 2 < limit * limit:
            return True
    return False


def _point_tangents(px: float, py: float, disc: Disc) -> list[tuple[float, float]]:
    cx, cy, radius = disc
    dx = px - cx
    dy = py - cy
    distance = math.hypot(dx, dy)
    if distance <= radius:
        return []
    base = math.atan2(dy, dx)
    alpha = math.acos(radius / distance)
    return [
        (cx + radius * math.cos(base + sign * alpha), cy + radius * math.sin(base + sign * alpha))
        for sign in (1.0, -1.0)
    ]


def _bitangents(a: Disc, b: Disc) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    ax, ay, ra = a
    bx, by, rb = b
    distance = math.hypot(bx - ax, by - ay)
    if distance == 0.0:
        return []
    base = math.atan2(by - ay, bx - ax)
    lines = []
    for sign_b in (1.0, -1.0):  # +1 external tangents, -1 internal tangents
        rb_signed = sign_b * rb
        cosine = (ra - rb_signed) / distance
        if abs(cosine) > 1.0:
            continue
        offset = math.acos(cosine)
        for sign in (1.0, -1.0):
            angle = base + sign * offset
            nx, ny = math.cos(angle), math.sin(angle)
            lines.append(((ax + ra * nx, ay + ra * ny), (bx + rb_signed * nx, by + rb_signed * ny)))
    return lines


class Arc(NamedTuple):
    """A piece of a disc's boundary: centre, radius, start angle and signed sweep (radians)."""

    x_m: float
    y_m: float
    radius_m: float
    start_rad: float
    sweep_rad: float
    """Positive counter-clockwise, negative clockwise."""


Edge = tuple[int, float, Arc | None]
"""A graph edge: neighbour node, length (m), and the arc it follows (None: a straight segment)."""


class ShortestPath(NamedTuple):
    """The shortest collision-free path: its length and its pieces."""

    length_m: float
    """Total length, metres."""
    nodes: tuple[tuple[float, float], ...]
    """Start, the tangent points in order, goal."""
    arcs: tuple[Arc | None, ...]
    """Per consecutive node pair: the arc followed between them, or None for a straight segment."""

    def polyline(self, max_sag_m: float = 0.05) -> list[tuple[float, float]]:
        """The path as points; arcs are sampled so no chord lies more than ``max_sag_m`` inside.

        A chord of an arc of radius R spanning angle ``a`` lies ``R (1 - cos(a/2))`` inside the
        arc; arcs are cut into pieces short enough to keep that below ``max_sag_m``.
        """
        points = [self.nodes[0]]
        for node, arc in zip(self.nodes[1:], self.arcs, strict=True):
            if arc is not None and arc.radius_m > max_sag_m:
                step = 2.0 * math.acos(1.0 - max_sag_m / arc.radius_m)
                pieces = max(1, math.ceil(abs(arc.sweep_rad) / step))
                for k in range(1, pieces):
                    angle = arc.start_rad + arc.sweep_rad * k / pieces
                    points.append(
                        (arc.x_m + arc.radius_m * math.cos(angle),
                         arc.y_m + arc.radius_m * math.sin(angle))
                    )
            points.append(node)
        return points


def shortest_path_length(
    start: tuple[float, float], goal: tuple[float, float], discs: Sequence[Disc]
) -> float | None:
    """Length in metres of the shortest path from ``start`` to ``goal`` avoiding every disc.

    Returns None when the start or the goal lies inside a disc, or no path exists (the goal is
    enclosed by overlapping discs).
    """
    path = shortest_path(start, goal, discs)
    return None if path is None else path.length_m


def shortest_path(
    start: tuple[float, float], goal: tuple[float, float], discs: Sequence[Disc]
) -> ShortestPath | None:
    """The shortest path from ``start`` to ``goal`` avoiding every disc (segments and arcs).

    Returns None when the start or the goal lies inside a disc, or no path exists (the goal is
    enclosed by overlapping discs).
    """
    scale = max([1.0, *(abs(v) for d in discs for v in d), *map(abs, start), *map(abs, goal)])
    tolerance = _EPS * scale * 1e3
    if _point_inside(*start, discs, tolerance) or _point_inside(*goal, discs, tolerance):
        return None
    if _segment_clear(*start, *goal, discs, tolerance):
        return ShortestPath(
            math.hypot(goal[0] - start[0], goal[1] - start[1]), (start, goal), (None,)
        )

    nodes: list[tuple[float, float]] = [start, goal]
    on_disc: list[list[int]] = [[] for _ in discs]
    edges: dict[int, list[Edge]] = {}

    def add_node(point: tuple[float, float], disc_index: int | None) -> int:
        nodes.append(point)
        index = len(nodes) - 1
        if disc_index is not None:
            on_disc[disc_index].append(index)
        return index

    def add_edge(i: int, j: int, length: float, arc: Arc | None = None) -> None:
        edges.setdefault(i, []).append((j, length, arc))
        back = None if arc is None else arc._replace(
            start_rad=arc.start_rad + arc.sweep_rad, sweep_rad=-arc.sweep_rad
        )
        edges.setdefault(j, []).append((i, length, back))

    # Every candidate segment first, then one vectorised clearance check of all of them.
    candidates: list[tuple[float, float, float, float, int, int]] = []  # a, b, owner a, owner b
    for endpoint_index in (0, 1):
        px, py = nodes[endpoint_index]
        for disc_index, disc in enumerate(discs):
            for tx, ty in _point_tangents(px, py, disc):
                candidates.append((px, py, tx, ty, -1 - endpoint_index, disc_index))
    for i in range(len(discs)):
        for j in range(i + 1, len(discs)):
            for (ax, ay), (bx, by) in _bitangents(discs[i], discs[j]):
                candidates.append((ax, ay, bx, by, i, j))
    clear = _segments_clear(candidates, discs, tolerance)
    for (ax, ay, bx, by, owner_a, owner_b), is_clear in zip(candidates, clear, strict=True):
        if not is_clear:
            continue
        node_a = -1 - owner_a if owner_a < 0 else add_node((ax, ay), owner_a)
        node_b = add_node((bx, by), owner_b)
        add_edge(node_a, node_b, math.hypot(bx - ax, by - ay))

    for disc_index, members in enumerate(on_disc):
        _add_arcs(disc_index, members, nodes, discs, tolerance, add_edge)

    found = _dijkstra(edges, 0, 1)
    if found is None:
        return None
    length, order, arcs = found
    return ShortestPath(length, tuple(nodes[n] for n in order), tuple(arcs))


def _add_arcs(
    disc_index: int,
    members: list[int],
    nodes: list[tuple[float, float]],
    discs: Sequence[Disc],
    tolerance: float,
    add_edge: Callable[[int, int, float, Arc | None], None],
) -> None:
    if len(members) < 2:
        return
    cx, cy, radius = discs[disc_index]
    # Only a disc that overlaps this one can cut one of its arcs.
    others = [
        d
        for k, d in enumerate(discs)
        if k != disc_index and math.hypot(d.x_m - cx, d.y_m - cy) < d.radius_m + radius - tolerance
    ]
    by_angle = sorted(
        members, key=lambda n: math.atan2(nodes[n][1] - cy, nodes[n][0] - cx) % math.tau
    )
    angles = [math.atan2(nodes[n][1] - cy, nodes[n][0] - cx) % math.tau for n in by_angle]
    count = len(by_angle)
    for k in range(count):
        start_angle = angles[k]
        end_angle = angles[(k + 1) % count] if k + 1 < count else angles[0] + math.tau
        sweep = end_angle - start_angle
        if _arc_clear(cx, cy, radius, start_angle, sweep, others, tolerance):
            arc = Arc(cx, cy, radius, start_angle, sweep)
            add_edge(by_angle[k], by_angle[(k + 1) % count], radius * sweep, arc)


def _arc_clear(
    cx: float,
    cy: float,
    radius: float,
    start_angle: float,
    sweep: float,
    others: Sequence[Disc],
    tolerance: float,
) -> bool:
    # Only a disc that overlaps this one can cut one of its arcs.
    overlapping = [
        d for d in others if math.hypot(d.x_m - cx, d.y_m - cy) < d.radius_m + radius - tolerance
    ]
    if not overlapping:
        return True
    steps = max(2, math.ceil(sweep / math.radians(1.0)))
    for step in range(steps + 1):
        angle = start_angle + sweep * step / steps
        if _point_inside(
            cx + radius * math.cos(angle), cy + radius * math.sin(angle), overlapping, tolerance
        ):
            return False
    return True


def _dijkstra(
    edges: dict[int, list[Edge]], source: int, target: int
) -> tuple[float, list[int], list[Arc | None]] | None:
    best = {source: 0.0}
    came_from: dict[int, tuple[int, Arc | None]] = {}
    queue = [(0.0, source)]
    while queue:
        cost, node = heapq.heappop(queue)
        if node == target:
            order = [node]
            arcs: list[Arc | None] = []
            while node != source:
                node, arc = came_from[node]
                order.append(node)
                arcs.append(arc)
            order.reverse()
            arcs.reverse()
            return cost, order, arcs
        if cost > best.get(node, math.inf):
            continue
        for neighbour, length, arc in edges.get(node, ()):
            candidate = cost + length
            if candidate < best.get(neighbour, math.inf):
                best[neighbour] = candidate
                came_from[neighbour] = (node, arc)
                heapq.heappush(queue, (candidate, neighbour))
    return None
