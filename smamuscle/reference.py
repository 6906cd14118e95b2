"""Reference profiles y_ref(t), in the plant's output units, sampled per control step."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Reference(Protocol):
    """A reference profile: y_ref(t) for t = 0 … n_steps − 1."""

    def values(self, n_steps: int) -> np.ndarray: ...


@dataclass(frozen=True)
class Constant:
    """y_ref(t) = value."""

    value: float

    def values(self, n_steps: int) -> np.ndarray:
        return np.full(n_steps, float(self.value))


@dataclass(frozen=True)
class Steps:
    """Piecewise constant: ``levels[i]`` from step ``starts[i]`` on (``starts[0] == 0``)."""

    starts: tuple[int, ...]
    levels: tuple[float, ...]

    def __post_init__(self):
        if len(self.starts) != len(self.levels) or not self.starts or self.starts[0] != 0:
            raise ValueError("Steps needs one level per start and starts[0] == 0")
        if list(self.starts) != sorted(self.starts):
            raise ValueError("Steps starts must be increasing")

    def values(self, n_steps: int) -> np.ndarray:
        index = np.searchsorted(self.starts, np.arange(n_steps), side="right") - 1
        return np.asarray(self.levels, dtype=float)[index]


def staircase(first: float, rise: float, n_levels: int, every: int) -> Steps:
    """``n_levels`` equal steps of ``rise``, one every ``every`` control steps."""
    return Steps(tuple(range(0, n_levels * every, every)),
                 tuple(first + rise * i for i in range(n_levels)))


@dataclass(frozen=True)
class Ramp:
    """From ``start`` to ``end`` over ``duration_steps`` control steps, then held."""

    start: float
    end: float
    duration_steps: int

    def values(self, n_steps: int) -> np.ndarray:
        fraction = np.clip(np.arange(n_steps) / max(self.duration_steps, 1), 0.0, 1.0)
        return self.start + (self.end - self.start) * fraction


@dataclass(frozen=True)
class Sine:
    """``mean + amplitude · sin(2π t / period_steps)``, for tracking tests."""

    mean: float
    amplitude: float
    period_steps: float

    def __post_init__(self):
        if not self.period_steps > 0:
            raise ValueError(f"Sine period_steps must be > 0, got {self.period_steps}")

    def values(self, n_steps: int) -> np.ndarray:
        return self.mean + self.amplitude * np.sin(2 * np.pi * np.arange(n_steps) / self.period_steps)
