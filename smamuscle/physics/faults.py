"""The faults of a physics plant, as one frozen, validated schedule (docs/faults.md).

Unit faults (the controller does not know them): broken wires (the first round(f·N)
give no force; their FSM and heating go on), missed broadcasts (a unit then keeps its
state) and heaters stuck on (the last round(f·N), heated whatever the FSM says).
Environment faults, each at the start of one control step: a change of the air
temperature (cooling changes; the wires keep their installation temperature) and a
mass added to the isotonic load or to a joint's link.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..plant import check_unit_faults, dead_units


@dataclass(frozen=True, kw_only=True)
class FaultSchedule:
    """Which units fail, and what changes around them when (see the module docstring)."""

    dead_fraction: float = 0.0      # broken wires (the first round(f·N))
    broadcast_loss: float = 0.0     # per-unit probability of missing a broadcast
    stuck_on_fraction: float = 0.0  # heaters stuck on (the last round(f·N))
    ambient_step_C: float = 0.0     # a change of the air temperature (K) ...
    ambient_step_at: int = 0        # ... at the start of this control step
    load_step_kg: float = 0.0       # mass added to the isotonic load or a joint's link (kg; < 0 removes) ...
    load_step_at: int = 0           # ... at the start of this control step

    def __post_init__(self):
        check_unit_faults(self.dead_fraction, self.broadcast_loss)
        if not 0.0 <= self.stuck_on_fraction <= 1.0:
            raise ValueError(f"stuck_on_fraction must be a fraction in [0, 1], got {self.stuck_on_fraction}")
        if not math.isfinite(self.load_step_kg) or self.load_step_at < 0:
            raise ValueError("load_step_kg must be finite and load_step_at a control step >= 0")
        if not math.isfinite(self.ambient_step_C) or self.ambient_step_at < 0:
            raise ValueError("ambient_step_C must be finite and ambient_step_at a control step >= 0")

    def n_dead(self, n_units: int) -> int:
        """The broken wires: the first ``n_dead``."""
        return dead_units(self.dead_fraction, n_units)

    def n_stuck(self, n_units: int) -> int:
        """The heaters stuck on: the last ``n_stuck``."""
        return dead_units(self.stuck_on_fraction, n_units)

    def ambient_change_K(self, period: int) -> float:
        """The air's change at the start of control step ``period`` (0: none)."""
        return self.ambient_step_C if period == self.ambient_step_at else 0.0

    def load_change_kg(self, period: int) -> float:
        """The mass added to the load at the start of control step ``period`` (0: none)."""
        return self.load_step_kg if period == self.load_step_at else 0.0
