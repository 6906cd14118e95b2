"""Every catalog entry is a plant recipe × a controller recipe × a reference that builds and runs."""
import ast
from pathlib import Path

import numpy as np
import pytest

from smamuscle import catalog, controllers
from smamuscle.simulate import simulate

PHYSICS = pytest.mark.physics


@pytest.mark.parametrize("name", [pytest.param(n, marks=[PHYSICS, pytest.mark.slow] if n.startswith("sma-") else [])
                                  for n in catalog.names()])
def test_every_catalog_entry_builds_and_runs_a_few_steps(name):
    scenario = catalog.load(name)
    entry = catalog.CATALOG[name]
    recipe = controllers.RECIPES[entry.controller]
    assert {p.name for p in recipe.parameters} <= set(scenario.parameters)
    trace = simulate(scenario, seed=0, runs=(0, 1), n_steps=3)
    assert trace.y.shape[:2] in ((2, 3), (3, 2)) and np.isfinite(trace.y).all()


def test_every_policy_has_a_recipe_and_every_recipe_a_catalog_row():
    used = {entry.controller for entry in catalog.CATALOG.values()}
    assert used == set(controllers.RECIPES)


def test_the_physics_imports_no_controller():
    """The MuJoCo boundary builds plants; the controller comes from the recipes above it."""
    physics = Path(catalog.__file__).parent / "physics"
    for path in physics.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                modules = {(node.module or "").rsplit(".", 1)[-1], *(a.name for a in node.names)}
                assert not modules & {"control", "estimate", "controllers"}, (path.name, ast.dump(node))


def test_compose_refuses_a_parameter_two_recipes_declare():
    from smamuscle import paper
    from smamuscle.scenario import ControllerRecipe, compose
    clash = ControllerRecipe("clash", (paper.N_THREADS,), controllers.kalman)
    with pytest.raises(ValueError, match="n_threads are declared by more than one"):
        compose("clash", "", paper.REFRACTORY, clash)


def test_an_empty_horizon_leaves_every_run_unsettled():
    from smamuscle.plant import run_seeds
    from smamuscle.simulate import closed_loop
    setup = catalog.load("paper-kalman").setup()
    settled = closed_loop(setup.plant, setup.estimator, setup.policy, np.zeros(0), run_seeds(0, range(3)))
    assert settled.tolist() == [-1, -1, -1]
