"""Scenarios: a plant, a controller (estimator + policy) and a reference, by name.

A scenario is a :class:`Scenario` value. Built-in ones are registered here by name;
a scenario script is any Python file that defines a module-level ``SCENARIO``.
"""
from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import control, estimate, markov, reference
from .plant import MarkovPlant


@dataclass(frozen=True)
class Scenario:
    """Everything one closed-loop experiment needs.

    The factories are called once per simulation (a physics plant may calibrate
    or load its cached calibration there).
    """

    name: str
    description: str
    make_plant: Callable[[], object]
    make_estimator: Callable[[], object]
    make_policy: Callable[[], object]
    reference: object
    n_steps: int
    montecarlo_steps: int | None = None
    details: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("make_plant", "make_estimator", "make_policy"):
            if not callable(getattr(self, name)):
                raise ValueError(f"Scenario {self.name!r}: {name} must be a callable factory")
        for name in ("n_steps", "montecarlo_steps"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, (int, np.integer)) or value < 1):
                raise ValueError(f"Scenario {self.name!r}: {name} must be an integer >= 1, got {value!r}")
        if not callable(getattr(self.reference, "values", None)):
            raise ValueError(f"Scenario {self.name!r}: reference needs a values(n_steps) method "
                             "(use smamuscle.reference.Constant, Steps, Ramp or Sine)")

    def reference_values(self, n_steps: int | None = None) -> np.ndarray:
        return self.reference.values(self.n_steps if n_steps is None else n_steps)

    def describe(self) -> dict:
        return {"description": self.description, "n_steps": self.n_steps,
                "reference": repr(self.reference), **self.details}


PAPER_N_TOTAL = 50
PAPER_Y_REF = 30.0


def paper_scenario(policy: str) -> Scenario:
    """Sec. V: the six-state Markov plant of eq 24-25, N_total = 50, y_ref = 30,
    everything (plant and estimator) relaxed at t = 0, no measurement noise."""
    plant_model = markov.refractory()
    if policy == "two-state":
        model = markov.two_state()
        make_estimator = lambda: estimate.PseudoInverse(model, PAPER_N_TOTAL)  # noqa: E731
        horizon, text = "one-step", "policy 1: two-state model, algebraic inverse (eq 6), one-step look-ahead (eq 4-5)"
    else:
        model = plant_model
        make_estimator = lambda: estimate.Kalman(model, PAPER_N_TOTAL)  # noqa: E731
        horizon, text = "K-step", "policy 2: six-state model, Kalman filter (eq 18-20), K-step look-ahead (eq 26-28)"
    return Scenario(
        name=f"paper-{'two-state' if policy == 'two-state' else 'kalman'}",
        description=f"Odhner & Asada 2009, Sec. V, {text}, on the six-state Markov plant",
        make_plant=lambda: MarkovPlant(plant_model, PAPER_N_TOTAL),
        make_estimator=make_estimator,
        make_policy=lambda: control.LookAhead(model, horizon),
        reference=reference.Constant(PAPER_Y_REF),
        n_steps=60,
        montecarlo_steps=1000,
        details={"n_units": PAPER_N_TOTAL, "plant": "markov", "controller_model": model.name,
                 "estimator": "pseudo-inverse" if policy == "two-state" else "kalman",
                 "policy": horizon},
    )


REGISTRY: dict[str, Callable[[], Scenario]] = {
    "paper-two-state": lambda: paper_scenario("two-state"),
    "paper-kalman": lambda: paper_scenario("kalman"),
}


def register(name: str, factory: Callable[[], Scenario]) -> None:
    REGISTRY[name] = factory


def registry() -> dict[str, Callable[[], Scenario]]:
    """Every registered scenario (the physics ones register on first use)."""
    from . import physics_scenarios  # noqa: F401  (registers sma-*)
    return REGISTRY


def load(name_or_path: str) -> Scenario:
    """A registered scenario by name, or the ``SCENARIO`` of a scenario script."""
    if name_or_path in registry():
        return REGISTRY[name_or_path]()
    path = Path(name_or_path)
    if path.suffix == ".py" and path.is_file():
        spec = importlib.util.spec_from_file_location(f"smamuscle_scenario_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        found = getattr(module, "SCENARIO", None)
        if not isinstance(found, Scenario):
            raise ValueError(f"{path} defines no SCENARIO = Scenario(...); add one")
        return found
    raise ValueError(f"unknown scenario {name_or_path!r}; choose one of "
                     f"{', '.join(sorted(REGISTRY))} or give a path to a scenario .py file")
