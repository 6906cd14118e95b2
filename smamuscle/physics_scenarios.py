"""The paper's two policies closed around the SMA physics (isometric scene).

Defaults: N = 50 Flexinol 0.100 mm LT (70 °C) wires (:class:`~smamuscle.wire.WireParams`),
driven at 0.17 A with the driver's resistance feedback holding a heated wire at 90 °C
(about 10 K above its stress-shifted A_f), 1.2 s control period, 2 ms physics step,
per-unit manufacturing variability on (1.5 % diameter, 0.5 % length, 2 K transformation
temperatures). With these, calibration finds the paper's structure, two delay states on
each side. The controller's model (d, K, force row, per-state variance r_j of eq 17)
comes from :mod:`smamuscle.calibrate`, cached.
"""
from __future__ import annotations

import functools

from . import control, estimate, markov, reference
from .calibrate import cached_calibration
from .physics_plant import PhysicsPlant
from .scenario import Scenario, register
from .wire import WireParams

N_UNITS = 50
Y_REF_UNITS = 30
PLANT_DEFAULTS = dict(wire=WireParams(), control_period_s=1.2, physics_step_s=0.002,
                      heater_current_A=0.17, hold_temperature_C=90.0)


def plant_factory(scene: str, n_units: int = N_UNITS):
    def make(agent_model):
        return PhysicsPlant(agent_model, n_units, scene, **PLANT_DEFAULTS)
    return make


@functools.lru_cache(maxsize=None)
def calibration(scene: str = "isometric"):
    key = repr((scene, N_UNITS, sorted((k, repr(v)) for k, v in PLANT_DEFAULTS.items()), "v1"))
    return cached_calibration(key, plant_factory(scene))


def physics_scenario(name: str, scene: str, policy: str, ref, n_steps: int, description: str) -> Scenario:
    def units():
        return calibration(scene).agent_model()

    def controller():
        cal = calibration(scene)
        if policy == "two-state":
            return markov.two_state((cal.force_row[0] * cal.unit_force_N, cal.unit_force_N))
        return cal.agent_model()

    def make_estimator():
        cal, model = calibration(scene), controller()
        if policy == "two-state":
            return estimate.PseudoInverse(model, N_UNITS)
        r = tuple(v * cal.unit_force_N ** 2 for v in cal.force_row_variance)
        return estimate.Kalman(model, N_UNITS, "estimated", r)

    class Reference:
        def values(self, n):
            return ref.values(n) * calibration(scene).unit_force_N

        def __repr__(self):
            return f"{ref!r} x unit force"

    return Scenario(
        name=name, description=description,
        make_plant=lambda: plant_factory(scene)(units()),
        make_estimator=make_estimator,
        make_policy=lambda: control.LookAhead(controller(), "one-step" if policy == "two-state" else "K-step"),
        reference=Reference(), n_steps=n_steps, montecarlo_steps=n_steps,
        details={"n_units": N_UNITS, "plant": f"physics/{scene}", "scene": scene,
                 "control_period_s": PLANT_DEFAULTS["control_period_s"],
                 "estimator": "pseudo-inverse" if policy == "two-state" else "kalman",
                 "policy": "one-step" if policy == "two-state" else "K-step"},
    )


def _register():
    constant = reference.Constant(Y_REF_UNITS)
    specs = [
        ("sma-two-state", "isometric", "two-state", constant, 40,
         "policy 1 on the SMA physics: two-state model, algebraic inverse, one-step look-ahead, y_ref = 30 units"),
        ("sma-kalman", "isometric", "kalman", constant, 40,
         "policy 2 on the SMA physics: calibrated refractory model, Kalman filter, K-step look-ahead, y_ref = 30 units"),
    ]
    for name, scene, policy, ref, steps, text in specs:
        register(name, functools.partial(physics_scenario, name, scene, policy, ref, steps, text))


_register()
