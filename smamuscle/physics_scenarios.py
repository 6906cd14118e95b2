"""The paper's policies closed around the SMA physics, in the three rigs.

Isometric (``sma-two-state``, ``sma-kalman``): N = 50 Flexinol 0.100 mm LT (70 °C)
wires (:class:`~smamuscle.wire.WireParams`), driven at 0.17 A with the driver's
resistance feedback holding a heated wire at 90 °C (about 10 K above its stress-shifted
A_f), 1.2 s control period, 2 ms physics step, per-unit manufacturing variability on
(1.5 % diameter, 0.5 % length, 2 K transformation temperatures). With these,
calibration finds the paper's structure, two delay states on each side.

Isotonic and spring staircases (``sma-isotonic-staircase``, ``sma-spring-staircase``):
the same wires and policy 2 (calibrated refractory model, Kalman filter, K-step
look-ahead) tracking a rising five-level staircase; the per-rig settings are in
:data:`RIGS` and explained there. The controller's model (d, K, output row, per-state
variance r_j of eq 17) always comes from :mod:`smamuscle.calibrate`, cached, identified
from the same output the controller measures.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

from . import control, estimate, markov, reference
from .calibrate import cached_calibration
from .physics_plant import PhysicsPlant
from .scenario import Scenario, register
from .wire import WireParams

N_UNITS = 50
Y_REF_UNITS = 30
PLANT_DEFAULTS = dict(wire=WireParams(), control_period_s=1.2, physics_step_s=0.002,
                      heater_current_A=0.17, hold_temperature_C=90.0)

#: A wire installed stretched by its bias load (the hanging weight, the bias spring).
#: In a taut isometric mount the cold wire holds only the 0.16 % transformation strain
#: it was installed with (the WireParams default). A wire reset by a bias load of about
#: 70 MPa (here 75 MPa from the weight, 70 MPa from the spring preload; PHYSICS.md §2:
#: "bias ≈ 70 MPa for reset") is detwinned by it and recovers 3-5 % on heating (usable
#: for long life; 6.7 % at most), so the cold wire holds the long-life
#: ``max_recoverable_strain`` of 4 %: a 4.0 mm stroke on 0.1 m.
STRETCHED_WIRE = WireParams(recoverable_strain=0.04)

#: Plant settings per rig. All keep the 0.17 A heater (steady state 82-98 °C between
#: martensite and austenite resistivity, so any hold below ~80 °C is reached, ~2 s after
#: switching on from cold, latent heat included) and the 2 ms physics step (every
#: control period below is an integer multiple of it).
#:
#: isotonic: output ``"position"``, the load's lift in mm: the load cell reads the
#:   29.4 N weight whatever the wires do (4e-6 change). Hold 70 °C, 2 K above the
#:   datasheet A_s: a heated wire starts to transform at 193 MPa and has finished at
#:   90 MPa (A band shifted by σ/C_A), so lifting the weight needs ~20 heated wires, and
#:   between ~20 and ~42 heated wires the per-wire stress lies inside that band: the
#:   wires transform only partly and the lift grows with the count (at 90 °C the lift
#:   is all or nothing). Period 0.6 s (whole-run RMS 0.39-0.52 mm, runs 0-3 of seed 0).
#:   Calibration finds 3 heating and 4 cooling delay states (K = 5).
#: spring: output ``"force"``, the load cell, = the bias-spring force at rest, an affine
#:   map of the stroke (27.5 N + 10 N/mm), in the same N as the isometric scenarios.
#:   Hold 70 °C: the force stays near the 25.7 N preload while the first ~16 heated
#:   wires take it over from the cold ones, then grows with the count up to the 48 N of
#:   a whole bundle held at 70 °C. Period 1.8 s (whole-run RMS 2.75-2.86 N, runs 0-3, most
#:   of it the climb to the first level). Calibration finds 1 heating and 1 cooling
#:   delay state (K = 2).
RIGS = {
    "isometric": dict(PLANT_DEFAULTS, output="force"),
    "isotonic": dict(PLANT_DEFAULTS, wire=STRETCHED_WIRE, control_period_s=0.6,
                     hold_temperature_C=70.0, output="position"),
    "spring": dict(PLANT_DEFAULTS, wire=STRETCHED_WIRE, control_period_s=1.8,
                   hold_temperature_C=70.0, output="force"),
}


def plant_settings(scene: str) -> dict:
    """The PhysicsPlant keyword arguments of ``scene``'s rig (a copy of :data:`RIGS`)."""
    if scene not in RIGS:
        raise ValueError(f"unknown scene {scene!r}; valid scenes: {', '.join(RIGS)}")
    return dict(RIGS[scene])


def plant_factory(scene: str, n_units: int = N_UNITS):
    settings = plant_settings(scene)

    def make(agent_model):
        return PhysicsPlant(agent_model, n_units, scene, **settings)
    return make


@functools.lru_cache(maxsize=None)
def calibration(scene: str = "isometric"):
    key = repr((scene, N_UNITS, sorted((k, repr(v)) for k, v in plant_settings(scene).items()), "v1"))
    return cached_calibration(key, plant_factory(scene))


@dataclass(frozen=True)
class InUnitOutputs:
    """A reference given in multiples of one contracted unit's output (e.g. y_ref = 30
    units, the paper's), scaled to the output's units by the scene's calibration."""

    ref: object
    scene: str

    def values(self, n_steps: int):
        return self.ref.values(n_steps) * calibration(self.scene).unit_output

    def __repr__(self):
        return f"{self.ref!r} x unit output"


#: Monte Carlo horizon of the constant-reference scenarios: long enough that essentially
#: every two-state run settles (its slowest of 1,000 took 65 steps); settled runs retire.
MONTECARLO_STEPS = 150


def physics_scenario(name: str, scene: str, policy: str, ref, n_steps: int, description: str,
                     montecarlo_steps: int | None = None) -> Scenario:
    """``ref`` is in the plant's output units (N or mm), or an :class:`InUnitOutputs`."""
    rig = plant_settings(scene)

    def units():
        return calibration(scene).agent_model()

    def controller():
        cal = calibration(scene)
        if policy == "two-state":
            return markov.two_state((cal.force_row[0] * cal.unit_output, cal.unit_output))
        return cal.agent_model()

    def make_estimator():
        cal, model = calibration(scene), controller()
        if policy == "two-state":
            return estimate.PseudoInverse(model, N_UNITS)
        # eq 17: per-unit variance from the manufacturing spread, plus the sensor noise
        r = tuple(v * cal.unit_output ** 2 for v in cal.force_row_variance)
        return estimate.Kalman(model, N_UNITS, "estimated", r,
                               sensor_variance=rig.get("sensor_noise_sd_N", 0.0) ** 2)

    output = rig["output"]
    return Scenario(
        name=name, description=description,
        make_plant=lambda: plant_factory(scene)(units()),
        make_estimator=make_estimator,
        make_policy=lambda: control.LookAhead(controller(), "one-step" if policy == "two-state" else "K-step"),
        reference=ref, n_steps=n_steps, montecarlo_steps=montecarlo_steps or n_steps,
        details={"n_units": N_UNITS, "plant": f"physics/{scene}", "scene": scene,
                 "output": output, "output_unit": "mm" if output == "position" else "N",
                 "control_period_s": rig["control_period_s"],
                 "hold_temperature_C": rig["hold_temperature_C"],
                 "recoverable_strain": rig["wire"].recoverable_strain,
                 "estimator": "pseudo-inverse" if policy == "two-state" else "kalman",
                 "policy": "one-step" if policy == "two-state" else "K-step"},
    )


#: The staircases: five rising levels, each held ``every`` control periods (isotonic
#: 24 x 0.6 s = 14.4 s, spring 16 x 1.8 s = 28.8 s; the spring's first level also has
#: to climb through the ~16 heated wires that only take over the preload). Rising,
#: because SMA hysteresis makes both rigs sticky downward (a wire that has transformed
#: under load gives its stroke back only in the M band, 165 MPa higher). Levels lie
#: inside what the rig can reach: lift 0.5-3.5 mm of the 4 mm stroke (relaxed −0.22 mm);
#: force 28-44 N between the relaxed 25.7 N and the 48 N of a bundle held at 70 °C.
ISOTONIC_STAIRCASE = reference.staircase(0.5, 0.75, 5, 24)      # mm
SPRING_STAIRCASE = reference.staircase(28.0, 4.0, 5, 16)        # N, within 26-48 N


def _register():
    constant = InUnitOutputs(reference.Constant(Y_REF_UNITS), "isometric")
    specs = [
        ("sma-two-state", "isometric", "two-state", constant, 40,
         "policy 1 on the SMA physics: two-state model, algebraic inverse, one-step look-ahead, y_ref = 30 units"),
        ("sma-kalman", "isometric", "kalman", constant, 40,
         "policy 2 on the SMA physics: calibrated refractory model, Kalman filter, K-step look-ahead, y_ref = 30 units"),
        ("sma-isotonic-staircase", "isotonic", "kalman", ISOTONIC_STAIRCASE, 120,
         "policy 2 lifting a 3 kg hanging load: load position (mm) tracks a 0.5-3.5 mm staircase"),
        ("sma-spring-staircase", "spring", "kalman", SPRING_STAIRCASE, 80,
         "policy 2 against a bias spring: load-cell force (N) tracks a 28-44 N staircase"),
    ]
    for name, scene, policy, ref, steps, text in specs:
        mc_steps = MONTECARLO_STEPS if scene == "isometric" else None
        register(name, functools.partial(physics_scenario, name, scene, policy, ref, steps, text, mc_steps))


_register()
