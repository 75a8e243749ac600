"""Plane geometry on plain floats: points, obstacles, finiteness checks.

The local frame is east/north in metres (x = east, y = north), origin at the mission origin.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple, overload


class Vec2(NamedTuple):
    """A point or vector in the local frame, metres (x = east, y = north)."""

    x: float
    y: float


class Obstacle(NamedTuple):
    """A circular obstacle: centre in the local frame and its own radius.

    ``radius_m`` is the obstacle's physical size (a peer drone's radius, a tree, a stale peer's
    grown uncertainty). The law treats the obstacle as a point with security radius
    ``r_m + radius_m`` and detection radius ``r_d + radius_m``.
    """

    x_m: float
    y_m: float
    radius_m: float = 0.0


class NonFiniteInputError(ValueError):
    """A position, goal or obstacle contains NaN or infinity."""

    def __init__(self, name: str, value: object) -> None:
        self.name = name
        self.value = value
        super().__init__(f"{name} must be finite, got {value!r}")


def require_finite(name: str, *values: float) -> None:
    """Raise ``NonFiniteInputError`` naming ``name`` if any value is NaN or infinite."""
    for value in values:
        if not math.isfinite(value):
            raise NonFiniteInputError(name, values if len(values) > 1 else value)


def path_length(points: Iterable[tuple[float, float]]) -> float:
    """Sum of the straight segments joining consecutive points, metres."""
    total = 0.0
    previous: tuple[float, float] | None = None
    for point in points:
        if previous is not None:
            total += math.hypot(point[0] - previous[0], point[1] - previous[1])
        previous = point
    return total


class ObstacleArray(Sequence[Obstacle]):
    """An immutable obstacle list that also holds its coordinates as numpy arrays.

    For large obstacle sets (tens to hundreds) the law's nearest-obstacle search is vectorised
    over these arrays, which beats a Python loop once the set is built; build it once when the set
    changes, not per tick. Behaves as a ``Sequence[Obstacle]`` everywhere else.
    """

    __slots__ = ("_items", "radius_m", "x_m", "y_m")

    def __init__(self, obstacles: Iterable[Obstacle | tuple[float, float, float]]) -> None:
        self._items = tuple(Obstacle(*o) for o in obstacles)
        import numpy as np

        data = np.array([tuple(o) for o in self._items], dtype=float).reshape(-1, 3)
        data.setflags(write=False)
        self.x_m = data[:, 0]
        self.y_m = data[:, 1]
        self.radius_m = data[:, 2]

    @overload
    def __getitem__(self, index: int) -> Obstacle: ...

    @overload
    def __getitem__(self, index: slice) -> tuple[Obstacle, ...]: ...

    def __getitem__(self, index: int | slice) -> Obstacle | tuple[Obstacle, ...]:
        return self._items[index]

    def __len__(self) -> int:
        return len(self._items)
