"""The scenario catalog: every registered scenario, a plant recipe × a controller recipe ×
a reference, by name; and scenario scripts by path.

Importing this module imports no plant: each row names its plant recipe as
``module:attribute``, imported when the scenario is first loaded. So the paper's
scenarios load without MuJoCo, and the physics ones import it only when asked for. The
controller recipes are :data:`smamuscle.controllers.RECIPES`.
"""
from __future__ import annotations

import dataclasses
import difflib
import importlib
import importlib.util
from pathlib import Path
from typing import NamedTuple

from .errors import ConfigError
from .scenario import ANGLE_SINE, CONSTANT, STAIRCASE, ReferenceRecipe, Scenario, compose


class Entry(NamedTuple):
    """One catalog row: the plant recipe (``module:attribute``), the
    controller recipe's name, the reference, a description and the defaults it changes."""

    plant: str
    controller: str
    reference: ReferenceRecipe
    description: str
    defaults: dict


PAPER, TWO_STATE_UNITS = "smamuscle.paper:REFRACTORY", "smamuscle.paper:TWO_STATE"
ISOMETRIC, ISOTONIC, SPRING, JOINT = (f"smamuscle.physics.rigs:{rig}" for rig in ("ISOMETRIC", "ISOTONIC", "SPRING",
                                                                                   "JOINT"))
ON_JOINT = ("a link on a hinge, turned by a flexor and an extensor bundle over a 5 mm pulley: the angle sets "
            "each bundle's count of contracted units (feed-forward of gravity and any return spring, feedback on "
            "the angle, co_contraction), which the K-step look-ahead steers on each bundle's Kalman prediction")
ON_PAPER = "on the six-state Markov plant"
ON_CELL = "on the SMA physics, isometric load cell"
#: the joint scenarios' joint and controller (docs/design.md, "The joint controller", "The return spring")
SPRUNG_JOINT = {"joint_spring_N_m_per_rad": 1.5, "co_contraction": 0.1, "control_period_s": 0.2, "preview_steps": 2}
#: the staircase: one 15° step inside the spring's reach (at ±15° it would take 90 % of a bundle's pull, 0.44 N m),
#: 10 s a level, on a gentler angle gain, previewed the refractory model's four heating steps (docs/design.md,
#: "The staircase")
STEP_JOINT = {**SPRUNG_JOINT, "y_ref_start": -7.5, "y_ref": 7.5, "staircase_levels": 2, "level_steps": 50,
              "angle_gain_per_deg": 0.02, "preview_steps": 4}


def _on_sprung(joint: dict) -> str:
    return (f"previewed {joint['preview_steps']} steps of {joint['control_period_s']:g} s ahead, on a hinge with a "
            f"{joint['joint_spring_N_m_per_rad']:g} N m/rad return spring")


#: name -> Entry
CATALOG = {
    "paper-two-state": Entry(PAPER, "two-state", CONSTANT, "Odhner & Asada 2009, Sec. V, policy 1: two-state "
                             f"model, algebraic inverse (eq 6), one-step look-ahead (eq 4-5), {ON_PAPER}", {}),
    "paper-kalman": Entry(PAPER, "kalman", CONSTANT, "Odhner & Asada 2009, Sec. V, policy 2: six-state model, "
                          f"Kalman filter (eq 18-20), K-step look-ahead (eq 26-28), {ON_PAPER}", {}),
    "paper-mmse": Entry(PAPER, "mmse", CONSTANT, "policy 2 with the variance-aware K-step look-ahead: the broadcast "
                        "minimising E[(y(t+K) − y_ref)²], the squared mean error plus the multinomial variance "
                        f"(eq 15), {ON_PAPER}", {}),
    "paper-mpc": Entry(PAPER, "mpc", CONSTANT, "policy 2 with receding-horizon stochastic MPC: the first broadcast "
                       "searched on a grid, then the K-step look-ahead on the predicted means, costing the settled "
                       f"output's squared error and variance over the horizon, {ON_PAPER}", {}),
    "paper-cautious": Entry(PAPER, "cautious", CONSTANT, "policy 2 with the overshoot-aware K-step look-ahead: "
                            "while the units just switched on could not be switched off, it aims at the quantile "
                            f"of the settled output that costs least, below y_ref, {ON_PAPER}", {}),
    "two-state-onestep": Entry(TWO_STATE_UNITS, "two-state", CONSTANT, "policy 1 (algebraic inverse, one-step "
                               "look-ahead) on a plant of N equal two-state units, whose output reveals N_C", {}),
    "two-state-dp": Entry(TWO_STATE_UNITS, "dp", CONSTANT, "the exact optimum on a plant of N equal two-state "
                          "units: value iteration on N_C minimises the expected settling step (without sensor "
                          "noise, a bound no policy beats there)", {}),
    "sma-two-state": Entry(ISOMETRIC, "two-state", CONSTANT, "policy 1 on the SMA physics: two-state model, "
                           "algebraic inverse, one-step look-ahead, isometric load cell", {}),
    "sma-kalman": Entry(ISOMETRIC, "kalman", CONSTANT, "policy 2 on the SMA physics: calibrated refractory model, "
                        "Kalman filter, K-step look-ahead, isometric load cell", {}),
    "sma-mmse": Entry(ISOMETRIC, "mmse", CONSTANT, "policy 2 with the variance-aware K-step look-ahead (minimum "
                      f"mean-square error) {ON_CELL}", {}),
    "sma-mpc": Entry(ISOMETRIC, "mpc", CONSTANT, f"policy 2 with receding-horizon stochastic MPC {ON_CELL}", {}),
    "sma-cautious": Entry(ISOMETRIC, "cautious", CONSTANT, f"policy 2 with the overshoot-aware K-step look-ahead "
                          f"{ON_CELL}", {}),
    "sma-isotonic-staircase": Entry(ISOTONIC, "kalman", STAIRCASE, "policy 2 lifting a 3 kg hanging load: load "
                                    "position (mm) tracks a rising staircase", {"y_ref_start": 0.5}),
    "sma-spring-staircase": Entry(SPRING, "kalman", STAIRCASE, "policy 2 against a bias spring: load-cell force "
                                  "(N) tracks a rising staircase", {"y_ref_start": 28.0}),
    "sma-joint-step": Entry(JOINT, "joint", STAIRCASE, f"{ON_JOINT}; the joint angle (deg) steps from rest to "
                            f"{STEP_JOINT['y_ref_start']:+g}° then {STEP_JOINT['y_ref']:+g}°, {_on_sprung(STEP_JOINT)}",
                            STEP_JOINT),
    "sma-joint-sine": Entry(JOINT, "joint", ANGLE_SINE, f"{ON_JOINT}; the joint angle (deg) tracks a sine, "
                            f"amplitude_deg at frequency_Hz, {_on_sprung(SPRUNG_JOINT)}", SPRUNG_JOINT),
}


def names() -> list[str]:
    return sorted(CATALOG)


def scenario(name: str) -> Scenario:
    """The registered scenario ``name``, composed from its row."""
    from .controllers import RECIPES
    entry = CATALOG[name]
    module, attribute = entry.plant.split(":")
    plant = getattr(importlib.import_module(module), attribute)
    return compose(name, entry.description, plant, RECIPES[entry.controller], entry.reference, **entry.defaults)


class ScenarioScriptError(ConfigError):
    """A scenario script that could not be loaded (CLI exit code 2); the message names it."""


def load(name_or_path: str) -> Scenario:
    """A registered scenario by name, or the ``SCENARIO`` of a scenario script (a .py path);
    its ``source`` says which, so that a worker process can load it again."""
    if name_or_path in CATALOG:
        return _from(name_or_path, scenario(name_or_path))
    path = Path(name_or_path)
    if path.suffix == ".py":
        if not path.is_file():
            raise ValueError(f"scenario script {name_or_path} does not exist; give the path of a .py file that "
                             "defines SCENARIO")
        return _from(str(path.resolve()), load_script(path))
    close = difflib.get_close_matches(name_or_path, names(), n=3, cutoff=0.6)
    hint = f"did you mean {' or '.join(close)}? " if close else ""
    raise ValueError(f"unknown scenario {name_or_path!r}; {hint}`smamuscle list` shows them all, or give the "
                     "path of a scenario .py file")


def _from(source: str, loaded: Scenario) -> Scenario:
    return dataclasses.replace(loaded, origin=(source, loaded.build))


def load_script(path: Path) -> Scenario:
    """Run a scenario script and return its module-level ``SCENARIO``, named after the
    script when it is a registered scenario with other parameters (``dead_units.py``, not
    ``paper-kalman``). Whatever the script raises, ``sys.exit()`` and KeyboardInterrupt
    included, is a :class:`ScenarioScriptError` naming it."""
    spec = importlib.util.spec_from_file_location(f"smamuscle_scenario_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise ScenarioScriptError(f"{path} cannot be loaded as a Python module; give a .py file that defines SCENARIO")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except BaseException as problem:          # noqa: B036 -- a script must not end the tool silently
        raise ScenarioScriptError(f"scenario script {path} failed while loading: {_described(problem)}") from None
    found = getattr(module, "SCENARIO", None)
    if not isinstance(found, Scenario):
        raise ScenarioScriptError(f"{path} defines no SCENARIO = smamuscle.scenario.Scenario(...); add one")
    return dataclasses.replace(found, name=path.name) if found.name in CATALOG else found


def _described(problem: BaseException) -> str:
    if isinstance(problem, SystemExit):
        return f"it called sys.exit({problem.code!r}); a script defines SCENARIO and returns"
    if isinstance(problem, KeyboardInterrupt):
        return "it raised KeyboardInterrupt"
    return f"{type(problem).__name__}: {problem}"
