"""The scenario catalog: every registered scenario by name, and scenario scripts by path.

Importing this module imports no scenario: each name maps to the ``module:function``
that builds it, imported when first named. So the paper's scenarios load without
MuJoCo, and the physics ones import it only when asked for.
"""
from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

from .scenario import Scenario

#: name -> "module:function" returning the Scenario
CATALOG = {
    "paper-two-state": "smamuscle.paper:two_state_scenario",
    "paper-kalman": "smamuscle.paper:kalman_scenario",
    "paper-mmse": "smamuscle.paper:mmse_scenario",
    "paper-mpc": "smamuscle.paper:mpc_scenario",
    "paper-cautious": "smamuscle.paper:cautious_scenario",
    "two-state-onestep": "smamuscle.paper:two_state_onestep_scenario",
    "two-state-dp": "smamuscle.paper:two_state_dp_scenario",
    "sma-two-state": "smamuscle.physics.scenarios:sma_two_state",
    "sma-kalman": "smamuscle.physics.scenarios:sma_kalman",
    "sma-mmse": "smamuscle.physics.scenarios:sma_mmse",
    "sma-mpc": "smamuscle.physics.scenarios:sma_mpc",
    "sma-cautious": "smamuscle.physics.scenarios:sma_cautious",
    "sma-isotonic-staircase": "smamuscle.physics.scenarios:sma_isotonic_staircase",
    "sma-spring-staircase": "smamuscle.physics.scenarios:sma_spring_staircase",
}


def names() -> list[str]:
    return sorted(CATALOG)


def load(name_or_path: str) -> Scenario:
    """A registered scenario by name, or the ``SCENARIO`` of a scenario script (a .py path)."""
    if name_or_path in CATALOG:
        module, function = CATALOG[name_or_path].split(":")
        return getattr(importlib.import_module(module), function)()
    path = Path(name_or_path)
    if path.suffix == ".py" and path.is_file():
        return load_script(path)
    raise ValueError(f"unknown scenario {name_or_path!r}; choose one of {', '.join(names())} "
                     "or give the path of a scenario .py file")


def load_script(path: Path) -> Scenario:
    """Run a scenario script and return its module-level ``SCENARIO``."""
    spec = importlib.util.spec_from_file_location(f"smamuscle_scenario_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    found = getattr(module, "SCENARIO", None)
    if not isinstance(found, Scenario):
        raise ValueError(f"{path} defines no SCENARIO = smamuscle.scenario.Scenario(...); add one")
    return found
