"""One seeded open-loop run per scene: the golden physics traces (``<scene>.npz``).

Every control period a broadcast drawn from a fixed Generator drives an 8-unit bundle;
the recorded signals are what a physics regression should hold still. Shared by
``tests/physics/test_golden.py`` and ``tests/golden/regenerate.py``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from smamuscle import markov
from smamuscle.physics import mjcf
from smamuscle.physics.plant import PhysicsPlant, Rig
from smamuscle.physics.wire import WireParams
from smamuscle.plant import run_seeds

HERE = Path(__file__).parent
SCENES = mjcf.SCENES
N_UNITS, N_PERIODS, SEED = 8, 15, 2009

#: per-signal tolerance (absolute, relative) and unit, for the comparison
TOLERANCES = {
    "load_cell_N": (1e-6, 1e-6, "N"),
    "temperature_C": (1e-6, 1e-8, "°C"),
    "martensite_fraction": (1e-6, 0.0, ""),
    "tension_N": (1e-6, 1e-6, "N"),
    "counts": (0, 0, "units"),
}


def path(scene: str) -> Path:
    return HERE / f"{scene}.npz"


def run(scene: str) -> dict:
    rig = Rig(scene, wire=WireParams(), control_period_s=0.2, physics_step_s=0.002, heater_current_A=0.17,
              hold_temperature_C=90.0)
    plant = PhysicsPlant(agent_model=markov.refractory(), n_units=N_UNITS, rig=rig)
    plant.reset(run_seeds(SEED, [0]))
    commands = np.random.default_rng(SEED).uniform(0.0, 0.6, size=(N_PERIODS, 1, 2))
    signals = {name: [] for name in TOLERANCES}
    for command in commands:
        plant.advance(command)
        units = plant.unit_signals()
        for name, value in (("load_cell_N", plant.measure()), ("counts", plant.counts()),
                            *((k, units[k]) for k in ("temperature_C", "martensite_fraction", "tension_N"))):
            signals[name].append(np.array(value[0], dtype=float))
    return {name: np.array(values) for name, values in signals.items()}


def differences(expected: dict, actual: dict) -> list[str]:
    """Readable lines, one per signal out of tolerance: where, by how much, expected vs got."""
    lines = []
    for name, (atol, rtol, unit) in TOLERANCES.items():
        want, got = expected[name], actual[name]
        if want.shape != got.shape:
            lines.append(f"{name}: shape {got.shape} != golden {want.shape}")
            continue
        excess = np.abs(got - want) - (atol + rtol * np.abs(want))
        if np.any(excess > 0):
            step, *unit_index = np.unravel_index(np.argmax(excess), excess.shape)
            at = f" unit {unit_index[0]}" if unit_index else ""
            lines.append(f"{name}: {np.count_nonzero(excess > 0)} samples out of tolerance; worst at period "
                         f"{step}{at}: golden {want[(step, *unit_index)]:.9g} {unit}, got "
                         f"{got[(step, *unit_index)]:.9g} {unit} (tolerance {atol} + {rtol}·|golden|)")
    return lines
