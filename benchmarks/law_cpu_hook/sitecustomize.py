"""Development-only: pair the running service's ``MapofPlusLaw.command`` with another revision's.

Put this folder on ``PYTHONPATH`` with ``LAW_CPU_AGAINST=REV`` (a git revision) and
``LAW_CPU_OUT=FILE``; in a ``mapof-service run`` process (nowhere else) every tick then runs both
laws on the same inputs, the order alternating per tick, and writes to FILE (every 100 ticks)
each variant's thread CPU per call as the first law of its tick (cold: the service's own tick
code ran just before, after ~50 ms of sleep) and as the second, and how many commands differed.
The service flies the current law's command. Without ``LAW_CPU_AGAINST`` only the service's
own law is timed (one law per tick, as deployed). Report: ``python benchmarks/bench_law.py
--service-report FILE``. Usage in docs/service.md ("Round 3", "The law").
"""

from __future__ import annotations

import os
import sys

if os.environ.get("LAW_CPU_OUT") and "run" in sys.argv:
    import json
    import time
    from pathlib import Path
    from typing import Any

    # sitecustomize runs before ``-m`` puts the working directory on sys.path: import the
    # service's checkout (bench_loop.py starts it in its repository), not an installed copy.
    sys.path.insert(0, os.getcwd())
    import mapof_service.core.law_plus as current

    _against = os.environ.get("LAW_CPU_AGAINST")
    _law = current.MapofPlusLaw
    _init, _set_obstacles, _set_route, _command = (
        _law.__init__, _law.set_static_obstacles, _law.set_route, _law.command
    )
    _stats: dict[str, Any] = {
        "against": _against, "ticks": 0, "differing": 0,
        "now_first": [], "now_second": [], "other_first": [], "other_second": [],
    }

    def _paired_init(self: Any, params: Any, plus: Any, uav_id: str = "") -> None:
        self._paired = _other.MapofPlusLaw(params, _other.MapofPlusParams(**plus.model_dump()),
                                           uav_id)
        _init(self, params, plus, uav_id)

    def _paired_set_obstacles(self: Any, obstacles: Any) -> None:
        _set_obstacles(self, obstacles)
        self._paired.set_static_obstacles(obstacles)

    def _paired_set_route(self: Any, route: Any) -> None:
        _set_route(self, route)
        self._paired.set_route(None if route is None else _other.Route(*route))

    def _paired_command(self: Any, position: Any, velocity: Any, goal: Any, peers: Any = ()) -> Any:
        _stats["ticks"] += 1
        other_peers = [_other.PeerState(*peer) for peer in peers]
        clock = time.thread_time_ns
        if _stats["ticks"] % 2:
            began = clock()
            result = _command(self, position, velocity, goal, peers)
            middle = clock()
            paired = self._paired.command(position, velocity, goal, other_peers)
            ended = clock()
            _stats["now_first"].append(middle - began)
            _stats["other_second"].append(ended - middle)
        else:
            began = clock()
            paired = self._paired.command(position, velocity, goal, other_peers)
            middle = clock()
            result = _command(self, position, velocity, goal, peers)
            ended = clock()
            _stats["other_first"].append(middle - began)
            _stats["now_second"].append(ended - middle)
        if tuple(result) != tuple(paired):
            _stats["differing"] += 1
        if _stats["ticks"] % 100 == 0:
            Path(os.environ["LAW_CPU_OUT"]).write_text(json.dumps(_stats))
        return result

    def _timed_command(self: Any, position: Any, velocity: Any, goal: Any, peers: Any = ()) -> Any:
        _stats["ticks"] += 1
        began = time.thread_time_ns()
        result = _command(self, position, velocity, goal, peers)
        _stats["now_first"].append(time.thread_time_ns() - began)
        if _stats["ticks"] % 100 == 0:
            Path(os.environ["LAW_CPU_OUT"]).write_text(json.dumps(_stats))
        return result

    if _against:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from bench_law import _law_at

        _other = _law_at(_against)
        _law.__init__ = _paired_init  # type: ignore[method-assign]
        _law.set_static_obstacles = _paired_set_obstacles  # type: ignore[method-assign]
        _law.set_route = _paired_set_route  # type: ignore[method-assign]
        _law.command = _paired_command  # type: ignore[method-assign]
    else:
        _law.command = _timed_command  # type: ignore[method-assign]
