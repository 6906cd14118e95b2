"""The physics plants: the paper's policies closed around the SMA physics, in three rigs, and
the joint (a link turned by two bundles) for the joint controller.

Isometric (``sma-two-state``, ``sma-kalman``, …): N = 50 Flexinol 0.100 mm LT (70 °C)
wires (:class:`~smamuscle.physics.wire.WireParams`), installed at 0.35 % and trained in
place, heated at up to the datasheet's 0.2 A with the driver holding a heated wire at
90 °C (9 K above A_f at the ~205 MPa hot isometric stress, so a unit 3σ warm still
finishes; well below Flexinol's ~100 °C overheating), 0.4 s control period, 10 ms
physics step (the convergence study, :mod:`smamuscle.physics.convergence`), per-unit
manufacturing variability on (:class:`~smamuscle.physics.wire.Variability`: 1.5 %
diameter, 0.02 % length, 2 K transformation temperatures). With these, calibration
finds the paper's structure, two delay states on each side. y_ref = 47.8 N is the
paper's 30 units of the calibrated 1.592 N unit force.

Isotonic and spring rigs (``sma-isotonic-staircase``, ``sma-spring-staircase``): the
same wires tracking a rising staircase from ``y_ref_start`` to ``y_ref``; the per-rig
settings are in :data:`RIGS` and explained there.

Each rig is a :class:`~smamuscle.scenario.PlantRecipe` (:data:`PLANTS`): it builds the
plant and hands the controller the model :mod:`smamuscle.physics.calibrate` identified
(cached) from the same output the controller measures: d, K, the output row and the
per-state variance r_j of eq 17. Every setting is a typed parameter
(:func:`rig_parameters`, and the plant parameters below).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from ..joint_control import Limb
from ..params import Param, ParameterError, Parameters
from ..scenario import (
    LATENCY_PERIODS,
    N_UNITS,
    SENSOR_FAULTS,
    SENSOR_NOISE_SD,
    UNIT_FAULTS,
    Y_REF,
    PlantBuild,
    PlantRecipe,
    check_reachable,
    sensor,
)
from . import joint, mjcf
from .bundle import UserScene
from .calibrate import cached_calibration
from .faults import FaultSchedule
from .plant import OUTPUTS, SCENES, PhysicsPlant, Rig
from .wire import WIRE_PARAMETER, ZERO_CELSIUS_K, Variability, WireParams, load_wire


@dataclass(frozen=True)
class RigDefaults:
    """What a rig fixes (its measured output) and its parameter defaults."""

    output: str
    defaults: dict

    @property
    def unit(self) -> str:
        return OUTPUTS[self.output]


#: The rigs. All heat at up to the datasheet's 0.2 A (the driver then holds the set
#: point, feed-forward plus feedback); each has the physics step its convergence study
#: picks (:mod:`smamuscle.physics.convergence`; README table), an integer divisor of its
#: control period. The wire is the same in every rig; a loaded rig's bias (weight,
#: spring preload) stretches and orients the cold wire, so its stroke is the full ε_L.
#:
#: isometric: no degree of freedom, so nothing for MuJoCo to integrate: 10 ms steps.
#: isotonic: output ``"position"``, the load's lift in mm (the load cell reads the 29.4 N
#:   weight whatever the wires do). Hold 70 °C, 2 K above the datasheet A_s: a heated
#:   wire transforms fully only while the weight it shares is light enough (the A band
#:   shifts by σ/C_A), so the lift grows with the count of heated wires instead of
#:   all-or-nothing. Period 0.6 s, step 1 ms (stable limit 6.4 ms). Calibration finds
#:   1 heating and 3 cooling delay states (K = 4), 4.1 mm for the whole bundle.
#:   Staircase 0.5-3.5 mm; the cold loaded bundle rests at 0 mm.
#: spring: output ``"force"``, the load cell, = the bias-spring force at rest, an affine
#:   map of the stroke (27.5 N + 10 N/mm), in the same N as the isometric scenarios.
#:   Hold 70 °C, period 0.6 s, step 5 ms (stable limit 6.3 ms). Calibration finds 2 and 2
#:   delay states (K = 3), 27.5 N relaxed to 52.6 N contracted. Staircase 28-44 N.
#: Staircases rise, because SMA hysteresis makes both rigs sticky downward (a wire that
#: has transformed under load gives its stroke back only in the M band, 26 K lower).
#: joint: output ``"angle"``, the hinge in deg; two bundles of n_units over a 5 mm pulley
#:   (models/README.md); the isometric rig's drive, period and hold; step 1 ms: 2 ms
#:   misses the 0.1° tolerance when every unit of both bundles switches at once (stable
#:   limit 4.3 ms at N = 50).
RIGS = {
    "isometric": RigDefaults("force", {}),
    "isotonic": RigDefaults("position", {"control_period_s": 0.6, "hold_temperature_C": 70.0,
                                         "physics_step_s": 0.001}),
    "spring": RigDefaults("force", {"control_period_s": 0.6, "hold_temperature_C": 70.0, "physics_step_s": 0.005}),
    "joint": RigDefaults("angle", {"physics_step_s": 0.001}),
}
assert set(RIGS) == set(SCENES), "every scene needs a rig"

#: the parameters that set up the physics (and so enter the calibration); the defaults
#: are :class:`Rig`'s, the isometric rig's
RIG_PARAMETERS = (
    WIRE_PARAMETER.replace(help=WIRE_PARAMETER.help + "; ambient_temperature_C overrides the file's ambient"),
    Param("control_period_s", float, Rig.control_period_s, "control period: one broadcast, then the physics runs for "
          "it; an integer multiple of physics_step_s", unit="s", above=0.0, maximum=60.0),
    Param("physics_step_s", float, Rig.physics_step_s, "physics step of the SMA model and MuJoCo; below the scene's "
          "stable limit (2/ω of its fastest mode)", unit="s", above=0.0, maximum=0.1),
    Param("heater_current_A", float, Rig.heater_current_A, "the driver's maximum current (heating a cold wire), in the "
          "contracting states; 0.2 A is the datasheet's current for a ~1 s contraction (drive=current only)",
          unit="A", above=0.0, maximum=1.0),
    Param("drive", str, Rig.drive, "the heater driver: 'current', an ideal current source of up to "
          "heater_current_A; 'voltage', PWM switching supply_voltage_V, so a wire takes at most V/R(ξ, ε) "
          "rms, R = ρ_e(ξ) ℓ (1+ε)²/A rising 25 % as it turns to austenite", choices=("current", "voltage")),
    Param("supply_voltage_V", float, Rig.supply_voltage_V, "the PWM driver's supply voltage (drive=voltage "
          "only); 2.5 V drives the datasheet's 0.2 A through a hot 100 mm wire (R = ρ_A ℓ/A = 12.7 Ω), 0.25 A through "
          "a cold one (10.2 Ω)", unit="V", above=0.0, maximum=48.0),
    Param("hold_temperature_C", float, Rig.hold_temperature_C, "temperature the heater driver holds a heated wire at "
          "(feed-forward of the steady-state loss plus feedback, no droop)", unit="°C", minimum=20.0, maximum=150.0),
    Param("ambient_temperature_C", float, 20.0, "still-air temperature around the wires", unit="°C",
          minimum=-40.0, maximum=60.0),
    Param("diameter_cv", float, Variability.diameter_cv, "unit-to-unit coefficient of variation of "
          "the wire diameter (log-normal)", minimum=0.0, maximum=0.2),
    Param("length_cv", float, Variability.length_cv, "unit-to-unit coefficient of variation of the "
          "installed wire length, i.e. of the pre-strain (log-normal)", minimum=0.0, maximum=0.01),
    Param("temperature_sd_K", float, Variability.temperature_sd_K, "unit-to-unit standard deviation "
          "of the transformation temperatures (all four move together)", unit="K", minimum=0.0,
          maximum=10.0),
)
#: the parameters of the measurement and the computation, which calibration ignores
#: faults of the physics plant only
PHYSICS_FAULTS = (
    Param("stuck_on_fraction", float, 0.0, "fraction of units whose heater is stuck on: heated (and held) "
          "whatever their state machine says (unknown to the controller)", minimum=0.0, maximum=1.0),
    Param("ambient_step_C", float, 0.0, "a change of the air temperature at step ambient_step_at, which "
          "changes cooling (the wires keep their installation temperature)", unit="K", minimum=-40.0,
          maximum=40.0),
    Param("ambient_step_at", int, 0, "the control step the ambient changes at", unit="control steps",
          minimum=0, maximum=10**6),
)
#: the isotonic rig's and the joint's only
LOAD_FAULTS = (
    Param("load_step_kg", float, 0.0, "mass added to the hanging load (the joint: to the link, at its centre "
          "of mass) at step load_step_at (negative: "
          "removed)", unit="kg", minimum=-2.9, maximum=10.0),
    Param("load_step_at", int, 0, "the control step the load changes at", unit="control steps", minimum=0,
          maximum=10**6),
)
#: the built-in joint's return spring (models/README.md)
JOINT_SPRING = Param("joint_spring_N_m_per_rad", float, 0.0, "a return spring on the joint's hinge, relaxed at 0° "
                     "(torque −k θ): the angle becomes a steady function of the two bundles' pulls, which otherwise "
                     "hold it wherever a move stopped; the joint controller feeds its torque forward",
                     unit="N m/rad", minimum=0.0, maximum=10.0)
#: the strain the built-in joint's wires are installed at (models/README.md)
JOINT_PRE_STRAIN = Param("joint_pre_strain_percent", float, joint.INSTALLED_STRAIN * 100, "the strain both of the "
                         "joint's bundles are installed at, at 0°: what either can recover while the other is "
                         "stretched (the joint's reach, ±20° at 2 %, shrinks with a smaller one). Heated against a "
                         "stretched antagonist a wire installed at 2 % stays part-transformed, a force that hardly "
                         "depends on its length; installed at 0.5 % it recovers nearly fully and is elastic, which "
                         "is what lets co-contraction stiffen the joint (scenarios/joint_stiffness.py)", unit="%",
                         above=0.0, maximum=joint.MAX_PRE_STRAIN * 100)
#: the most wires a physics scenario builds
MAX_UNITS = 10_000
RUN_PARAMETERS = (
    LATENCY_PERIODS.replace(aliases=("sensor_latency_periods",)),
    Param("n_threads", int, 2, "threads that step the runs (results do not depend on it)", minimum=1,
          maximum=64),
    Param("fascicles", int, 0, "MuJoCo tendons the wires are grouped into, each a fascicle of parallel "
          "wires that keep their own thermal and phase state (0: a bench rig gets one tendon per wire up "
          "to 100 wires, then 100 fascicles; the joint, whose wires share one path, one per bundle)",
          minimum=0, maximum=MAX_UNITS),
)
def rig_parameters(scene: str) -> Parameters:
    """The physics parameters of ``scene``'s rig, with its defaults (what ``calibrate`` takes)."""
    if scene not in RIGS:
        raise ValueError(f"unknown scene {scene!r}; valid scenes: {', '.join(RIGS)}")
    return Parameters(RIG_PARAMETERS).with_defaults(**RIGS[scene].defaults)


def rig(scene: str, p: Parameters) -> Rig:
    """The :class:`Rig` of ``scene`` set up by parameters ``p``."""
    if not p.hold_temperature_C > p.ambient_temperature_C:
        raise ParameterError(f"parameter hold_temperature_C={p.hold_temperature_C:g} must lie above "
                             f"ambient_temperature_C={p.ambient_temperature_C:g} °C: the driver only heats")
    defaults = RIGS[scene]
    wire = load_wire(p.wire).replace(ambient_temperature_K=p.ambient_temperature_C + ZERO_CELSIUS_K)
    return Rig(scene, defaults.output, wire, control_period_s=p.control_period_s, physics_step_s=p.physics_step_s,
               heater_current_A=p.heater_current_A, hold_temperature_C=p.hold_temperature_C,
               variability=Variability(p.diameter_cv, p.length_cv, p.temperature_sd_K), drive=p.drive,
               supply_voltage_V=p.supply_voltage_V, joint_spring_N_m_per_rad=p.get(JOINT_SPRING.name) or 0.0,
               joint_pre_strain=_joint_pre_strain(p))


def _joint_pre_strain(p: Parameters) -> float:
    percent = p.get(JOINT_PRE_STRAIN.name)
    return joint.INSTALLED_STRAIN if percent is None else percent / 100


def _plant_parameters(scene: str) -> tuple[Param, ...]:
    """The typed parameters of a physics plant: ensemble, sensor, faults, run and rig ones."""
    unit = RIGS[scene].unit
    return (N_UNITS.replace(maximum=MAX_UNITS), SENSOR_NOISE_SD.replace(unit=unit),
            *(f.replace(unit=unit) if f.unit else f for f in SENSOR_FAULTS), *UNIT_FAULTS, *PHYSICS_FAULTS,
            *(LOAD_FAULTS if scene in ("isotonic", "joint") else ()), *RUN_PARAMETERS, *rig_parameters(scene).specs)


@dataclass(frozen=True)
class UserJoint:
    """A joint of the user's own model (:func:`user_joint`): the scene, what its controller knows
    of the limb, and the strain its wires are installed at in the model's rest pose."""

    scene: UserScene
    limb: Limb
    pre_strain: float = joint.INSTALLED_STRAIN

    def wire(self, wire: WireParams, physics_step_s: float) -> WireParams:
        """``wire`` cut to the length of its path at the model's rest pose (the mean over the wires,
        to 0.1 µm, so that a model drawn to a round length shares that wire's calibration)."""
        model = self.scene.compiled(physics_step_s)
        rest = np.concatenate([mjcf.BundleIndex.from_model(model, b).rest_length_m for b in self.scene.bundles])
        return wire.replace(length_m=round(float(np.mean(rest)), 7))


def _build(scene: str, p: Parameters, user: UserJoint | None = None) -> PlantBuild:
    """The plant, and the calibrated model and r_j (eq 17: the manufacturing spread) its controller is
    given. A joint's bundles (the built-in one's, or ``user``'s) are calibrated on the isometric load
    cell with the joint's wire, drive and periods (their own output, the angle, is no unit's), and
    its limb is handed over too."""
    the_rig = rig(scene, p)
    is_joint = scene == joint.SCENE
    bench = (dataclasses.replace(the_rig, scene="isometric", output="force", joint_spring_N_m_per_rad=0.0,
                                 joint_pre_strain=joint.INSTALLED_STRAIN)
             if is_joint else the_rig)
    if user is not None:                               # its wires cut to their paths, installed stretched
        wire = user.wire(the_rig.wire, p.physics_step_s)
        bench = dataclasses.replace(bench, wire=wire)
        the_rig = dataclasses.replace(the_rig, scene=user.scene, wire=wire.replace(pre_strain=user.pre_strain))
    cal = cached_calibration(bench).for_units(p.n_units)
    units = cal.agent_model()                           # the plant's FSM, output row in N or mm
    if is_joint:
        check_angles(p, the_rig.joint_pre_strain if user is None else None)
    else:
        check_reachable(p, units.force_row)
    faults = FaultSchedule(dead_fraction=p.dead_fraction, broadcast_loss=p.broadcast_loss,
                           stuck_on_fraction=p.stuck_on_fraction, ambient_step_C=p.ambient_step_C,
                           ambient_step_at=p.ambient_step_at, load_step_kg=p.get("load_step_kg") or 0.0,
                           load_step_at=p.get("load_step_at") or 0)
    plant = PhysicsPlant(agent_model=units, n_units=p.n_units, rig=the_rig, sensor=sensor(p, p.latency_periods),
                         n_threads=p.n_threads, faults=faults, fascicles=min(p.fascicles, p.n_units))
    variance = tuple(v * cal.unit_output ** 2 for v in cal.force_row_variance)
    limb = (user.limb if user else limb_of(plant.bundle.model)) if is_joint else None
    return PlantBuild(plant, units, variance, limb)


def user_joint(scene: UserScene, limb: Limb, pre_strain: float = joint.INSTALLED_STRAIN) -> PlantRecipe:
    """The joint plant recipe of a model of your own: ``scene`` (a
    :class:`~smamuscle.physics.bundle.UserScene` whose first bundle flexes the joint and
    whose second extends it, with a jointpos sensor ``joint_angle``), its ``limb`` (moment
    arm, gravity torque, and the stiffness of any spring the model has on the joint), the
    wires cut to their paths at the model's rest pose and installed at ``pre_strain``; the
    joint's parameters and defaults but the built-in joint's spring and pre-strain. Compose it with the
    ``joint`` controller (:func:`smamuscle.scenario.compose`)."""
    if len(scene.bundles) != 2:
        raise ValueError(f"a joint needs two bundles, the flexor then the extensor; {scene} has {len(scene.bundles)}")
    if not 0.0 <= pre_strain < 0.08:
        raise ValueError(f"pre_strain must be a strain in [0, 0.08), got {pre_strain!r}")
    user = UserJoint(scene, limb, pre_strain)
    return PlantRecipe(scene.name, _plant_parameters(joint.SCENE), JOINT.y_ref, lambda p: _build(joint.SCENE, p, user),
                       ISOMETRIC_STEPS, MONTECARLO_STEPS)


#: the joint angles a reference may ask for: inside the ±25° limits, where either bundle,
#: heated against the cold other, turns the link by ~21° (models/README.md), at the 2 %
#: pre-strain; in proportion to a smaller one, which is all a wire can recover
REACH_DEG = 20.0


def reach_deg(pre_strain: float) -> float:
    """:data:`REACH_DEG`, scaled down with a pre-strain below the default 2 % (not up with a larger one)."""
    return REACH_DEG * min(1.0, pre_strain / joint.INSTALLED_STRAIN)


def check_angles(p: Parameters, pre_strain: float | None) -> None:
    """Refuse a joint reference beyond :func:`reach_deg` of the built-in joint's ``pre_strain``
    (``joint_pre_strain_percent``), or :data:`REACH_DEG` on a model of your own (None: its arm and
    wires are its own, so the built-in joint's scaling does not apply)."""
    reach = REACH_DEG if pre_strain is None else reach_deg(pre_strain)
    at = "" if pre_strain is None else f" at joint_pre_strain_percent={pre_strain * 100:g}"
    for name in ("y_ref", "y_ref_start", "amplitude_deg"):
        value = p.get(name)
        if value is not None and abs(value) > reach:
            raise ParameterError(f"parameter {name}={value:g} deg is out of the joint's reach: the bundles turn "
                                 f"the link by at most ±{reach:g}°{at} (its limits are ±25°); choose "
                                 f"|{name}| <= {reach:g}")


def limb_of(model: mujoco.MjModel) -> Limb:
    """The joint's moment arm (the pulley's radius), its gravity torque level and its spring, from the model."""
    pulley = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, joint.PULLEY)
    hinge = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint.JOINT)
    return Limb(float(model.geom_size[pulley][0]), joint.gravity_torque_N_m(model, 0.0),
                float(model.jnt_stiffness[hinge]))


def _recipe(scene: str, y_ref: Param, *scene_parameters: Param) -> PlantRecipe:
    return PlantRecipe(scene, (*_plant_parameters(scene), *scene_parameters), y_ref, lambda p: _build(scene, p),
                       ISOMETRIC_STEPS, MONTECARLO_STEPS)


#: horizon of one run under a constant reference (24 s at 0.4 s; sma-kalman's slowest of
#: 1,000 runs settled at step 36), and of a Monte Carlo: long enough that essentially every
#: two-state run settles (its slowest of 1,000 took 137 steps); settled runs retire
ISOMETRIC_STEPS, MONTECARLO_STEPS = 60, 300
#: the physics plants, one per rig
ISOMETRIC = _recipe("isometric", Y_REF.replace(default=47.8, unit="N", help="the reference force y_ref (47.8 N: "
                    "the paper's 30 units of the default rig's calibrated 1.592 N unit force)"))
ISOTONIC = _recipe("isotonic", Y_REF.replace(default=3.5, unit="mm", help="the reference lift of the load"))
SPRING = _recipe("spring", Y_REF.replace(default=44.0, unit="N", help="the reference load-cell force"))
JOINT = _recipe("joint", Y_REF.replace(default=15.0, unit="deg", minimum=-REACH_DEG, maximum=REACH_DEG,
                                       help="the reference joint angle (+ = flexion)"), JOINT_SPRING, JOINT_PRE_STRAIN)
