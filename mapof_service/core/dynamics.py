"""The paper's UAV model for simulation (eqs. 9-10): m xi'' = F_sigma(xi) - k_d xi'."""

from __future__ import annotations

import math
from typing import Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

#: Most integration steps one run may take (t_max_s / dt_s): 2 000 000 steps is ~1 min of CPU
#: here; more is a typo (dt_s 1e-9, t_max_s 1e12), not a simulation.
MAX_SIMULATION_STEPS = 2_000_000


class SecondOrderParams(BaseModel):
    """Parameters of the second-order model and of a simulation run."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    mass_kg: float = Field(gt=0, description="UAV mass m, kg (the paper's QAV250: 0.619).")
    k_d: float = Field(gt=0, description="Velocity dissipation gain k_d, N s/m.")
    dt_s: float = Field(default=0.001, gt=0, le=0.1, description="Integration step, seconds.")
    t_max_s: float = Field(default=60.0, gt=0, description="Time limit of a run, seconds.")
    arrival_tolerance_m: float = Field(
        default=0.05, gt=0, description="Distance to the goal that counts as arrived, metres."
    )
    max_speed_m_s: float | None = Field(
        default=None,
        gt=0,
        description="Optional speed limit, m/s (real copters fly at 1-2 m/s); None = unlimited.",
    )

    @model_validator(mode="after")
    def _bounded_steps(self) -> Self:
        steps = math.ceil(self.t_max_s / self.dt_s)
        if steps > MAX_SIMULATION_STEPS:
            raise ValueError(
                f"t_max_s / dt_s = {self.t_max_s:g} / {self.dt_s:g} = {steps:.3g} steps, more "
                f"than the limit of {MAX_SIMULATION_STEPS} steps: raise dt_s or lower t_max_s"
            )
        return self


def second_order_step(
    x: float,
    y: float,
    vx: float,
    vy: float,
    fx: float,
    fy: float,
    *,
    mass_kg: float,
    k_d: float,
    dt_s: float,
    max_speed_m_s: float | None = None,
) -> tuple[float, float, float, float]:
    """Advance m xi'' = F - k_d xi' by one semi-implicit Euler step; returns (x, y, vx, vy).

    The velocity is updated first and then clipped to ``max_speed_m_s`` (if given), and the
    position is advanced with the new velocity.
    """
    vx += (fx - k_d * vx) / mass_kg * dt_s
    vy += (fy - k_d * vy) / mass_kg * dt_s
    if max_speed_m_s is not None:
        speed = math.hypot(vx, vy)
        if speed > max_speed_m_s:
            scale = max_speed_m_s / speed
            vx *= scale
            vy *= scale
    return x + vx * dt_s, y + vy * dt_s, vx, vy
