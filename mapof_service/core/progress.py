"""Progress toward the goal: the stuck detector's arithmetic (pure; the service and fleet_sim).

A drone is *stuck* when its goal has not come ``min_progress_m`` closer for ``stuck_time_s``,
not counting the time ``mapof_plus`` spent on something that is no deadlock (``excused``):

- **giving way to a moving peer** (``PlusCommand.giving_way``): in a crowd the law resolves a
  meeting by letting one drone wait or back off while the others pass, which can take longer
  than ``stuck_time_s`` (issue 10: in ``configs/fleet/demo.yaml`` one drone waits ~20 s);
- **flying its planned route unobstructed** (mode ``route``, filter idle): the route is
  collision-free and ends at the goal, so flying it is progress even while the straight
  distance grows (the corridor rule's detour round a peer it yields to).

What stays stuck: a standoff (nothing around is moving), a goal held by a hovering peer, the
filter wedging the drone against a still obstacle, the paper's law's chattering (it is never
excused). A crowd that never clears is still caught, by ``crowd_time_s``: no progress at all for
that long is stuck even while excused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mapof_service.core.law_plus import PlusCommand


def excused(command: PlusCommand | None) -> bool:
    """Whether time spent on ``command`` does not count toward ``stuck_time_s``."""
    if command is None:
        return False
    return command.giving_way or (command.mode == "route" and not command.filter_active)


@dataclass(frozen=True, slots=True)
class Progress:
    """Progress toward the goal (immutable)."""

    best_m: float = math.inf
    """The closest distance to the goal since the last reset, m."""
    best_at_s: float = 0.0
    """Monotonic time of the last real progress, s."""
    last_s: float = 0.0
    """Time of the last update, s."""
    excused_s: float = 0.0
    """Time since ``best_at_s`` that does not count (``excused``), s."""

    @staticmethod
    def reset(now_s: float) -> Progress:
        """Start measuring progress afresh (new goal, resume)."""
        return Progress(math.inf, now_s, now_s)

    def update(
        self,
        now_s: float,
        distance_to_goal_m: float,
        min_progress_m: float,
        excused: bool = False,
    ) -> Progress:
        """Feed the current distance to the goal and whether this moment is excused.

        The interval since the previous update counts as excused when this update says so.
        """
        if distance_to_goal_m < self.best_m - min_progress_m or math.isinf(self.best_m):
            return Progress(distance_to_goal_m, now_s, now_s)
        waited = self.excused_s + (max(0.0, now_s - self.last_s) if excused else 0.0)
        return Progress(self.best_m, self.best_at_s, now_s, waited)

    def no_progress_s(self, now_s: float) -> float:
        """Time since the last real progress, s."""
        return now_s - self.best_at_s

    def stalled_s(self, now_s: float) -> float:
        """Time since the last real progress that was not excused, s."""
        return now_s - self.best_at_s - self.excused_s

    def stuck(self, now_s: float, stuck_time_s: float, crowd_time_s: float = math.inf) -> bool:
        """Stalled for more than ``stuck_time_s``, or no progress at all for ``crowd_time_s``."""
        return self.stalled_s(now_s) > stuck_time_s or self.no_progress_s(now_s) > crowd_time_s
