"""The paper's policies closed around the SMA physics, in the three rigs.

Isometric (``sma-two-state``, ``sma-kalman``): N = 50 Flexinol 0.100 mm LT (70 °C)
wires (:class:`~smamuscle.physics.wire.WireParams`), installed at 0.35 % and trained in
place, heated at up to the datasheet's 0.2 A with the driver holding a heated wire at
90 °C (9 K above A_f at the ~205 MPa hot isometric stress, so a unit 3σ warm still
finishes; well below Flexinol's ~100 °C overheating), 0.4 s control period, 5 ms
physics step (the convergence study, :mod:`smamuscle.physics.convergence`), per-unit
manufacturing variability on (:class:`~smamuscle.physics.wire.Variability`: 1.5 %
diameter, 0.02 % length, 2 K transformation temperatures). With these, calibration
finds the paper's structure, two delay states on each side. y_ref = 47.8 N is the
paper's 30 units of the calibrated 1.592 N unit force.

Isotonic and spring staircases (``sma-isotonic-staircase``, ``sma-spring-staircase``):
the same wires and policy 2 (calibrated refractory model, Kalman filter, K-step
look-ahead) tracking a rising staircase from ``y_ref_start`` to ``y_ref``; the per-rig
settings are in :data:`RIGS` and explained there. The controller's model (d, K, output
row, per-state variance r_j of eq 17) always comes from
:mod:`smamuscle.physics.calibrate`, cached, identified from the same output the
controller measures.

Every setting is a typed parameter (:func:`rig_parameters`, and the scenario sets below).
"""
from __future__ import annotations

from dataclasses import dataclass

from .. import control, estimate, markov, reference
from ..params import Param, ParameterError, Parameters
from ..scenario import (
    DEAD_ESTIMATE,
    LATENCY_PERIODS,
    MPC_PARAMETERS,
    N_UNITS,
    OVERSHOOT_WEIGHT,
    PROCESS_NOISE,
    SENSOR_FAULTS,
    SENSOR_NOISE_SD,
    UNIT_FAULTS,
    VARIANCE_WEIGHT,
    Y_REF,
    Scenario,
    Setup,
    check_reachable,
    dead_aware,
    known_broadcast_loss,
    known_latency,
    sensor,
)
from . import mjcf
from .calibrate import cached_calibration
from .plant import PhysicsPlant, Rig
from .wire import WIRE_PARAMETER, ZERO_CELSIUS_K, Variability, load_wire


@dataclass(frozen=True)
class RigDefaults:
    """What a rig fixes (its measured output) and its parameter defaults."""

    output: str
    defaults: dict


#: The rigs. All heat at up to the datasheet's 0.2 A (the driver then holds the set
#: point, feed-forward plus feedback); each has the physics step its convergence study
#: picks (:mod:`smamuscle.physics.convergence`; README table), an integer divisor of its
#: control period. The wire is the same in every rig; a loaded rig's bias (weight,
#: spring preload) stretches and orients the cold wire, so its stroke is the full ε_L.
#:
#: isometric: no degree of freedom, so nothing for MuJoCo to integrate: 5 ms steps.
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
RIGS = {
    "isometric": RigDefaults("force", {}),
    "isotonic": RigDefaults("position", {"control_period_s": 0.6, "hold_temperature_C": 70.0,
                                         "physics_step_s": 0.001}),
    "spring": RigDefaults("force", {"control_period_s": 0.6, "hold_temperature_C": 70.0, "physics_step_s": 0.005}),
}
assert set(RIGS) == set(mjcf.SCENES), "every scene needs a rig"

#: the parameters that set up the physics (and so enter the calibration); the defaults
#: are the isometric rig's
RIG_PARAMETERS = (
    WIRE_PARAMETER.replace(help=WIRE_PARAMETER.help + "; ambient_temperature_C overrides the file's ambient"),
    Param("control_period_s", float, 0.4, "control period: one broadcast, then the physics runs for it; "
          "an integer multiple of physics_step_s", unit="s", above=0.0, maximum=60.0),
    Param("physics_step_s", float, 0.005, "physics step of the SMA model and MuJoCo; below the scene's "
          "stable limit (2/ω of its fastest mode)", unit="s", above=0.0, maximum=0.1),
    Param("heater_current_A", float, 0.2, "the driver's maximum current (heating a cold wire), in the "
          "contracting states; 0.2 A is the datasheet's current for a ~1 s contraction (drive=current only)",
          unit="A", above=0.0, maximum=1.0),
    Param("drive", str, "current", "the heater driver: 'current', an ideal current source of up to "
          "heater_current_A; 'voltage', PWM switching supply_voltage_V, so a wire takes at most V/R(ξ, ε) "
          "rms, R = ρ_e(ξ) ℓ (1+ε)²/A rising 25 % as it turns to austenite", choices=("current", "voltage")),
    Param("supply_voltage_V", float, 2.5, "the PWM driver's supply voltage (drive=voltage only); 2.5 V "
          "drives the datasheet's 0.2 A through a hot 100 mm wire (R = ρ_A ℓ/A = 12.7 Ω), 0.25 A through "
          "a cold one (10.2 Ω)", unit="V", above=0.0, maximum=48.0),
    Param("hold_temperature_C", float, 90.0, "temperature the heater driver holds a heated wire at "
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
#: the isotonic rig's only
LOAD_FAULTS = (
    Param("load_step_kg", float, 0.0, "mass added to the hanging load at step load_step_at (negative: "
          "removed)", unit="kg", minimum=-2.9, maximum=10.0),
    Param("load_step_at", int, 0, "the control step the load changes at", unit="control steps", minimum=0,
          maximum=10**6),
)
#: the most wires a physics scenario builds
MAX_UNITS = 10_000
RUN_PARAMETERS = (
    LATENCY_PERIODS.replace(aliases=("sensor_latency_periods",)),
    Param("n_threads", int, 2, "threads that step the runs (results do not depend on it)", minimum=1,
          maximum=64),
    Param("fascicles", int, 0, "MuJoCo tendons the wires are grouped into, each a fascicle of parallel "
          "wires that keep their own thermal and phase state (0: one tendon per wire up to 100 wires, "
          "then 100 fascicles)", minimum=0, maximum=MAX_UNITS),
)
STAIRCASE_PARAMETERS = (
    Param("y_ref_start", float, 0.0, "first level of the staircase"),
    Param("staircase_levels", int, 5, "levels of the staircase, evenly spaced from y_ref_start to "
          "y_ref", minimum=2, maximum=100),
    Param("level_steps", int, 24, "control steps each level is held", unit="control steps", minimum=1,
          maximum=10_000),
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
    return Rig(scene, defaults.output, wire, p.control_period_s, p.physics_step_s, p.heater_current_A,
               p.hold_temperature_C, Variability(p.diameter_cv, p.length_cv, p.temperature_sd_K),
               drive=p.drive, supply_voltage_V=p.supply_voltage_V)




def scenario_parameters(scene: str, policy: str, y_ref: Param, staircase: bool, **defaults) -> Parameters:
    """The typed parameters of a physics scenario: common, controller, run and rig ones."""
    unit = y_ref.unit
    specs = [N_UNITS.replace(maximum=MAX_UNITS), y_ref, SENSOR_NOISE_SD.replace(unit=unit),
             *(f.replace(unit=unit) if f.unit else f for f in SENSOR_FAULTS), *UNIT_FAULTS, *PHYSICS_FAULTS]
    specs += list(LOAD_FAULTS) if scene == "isotonic" else []
    if staircase:
        specs += [p.replace(unit=unit) if p.name == "y_ref_start" else p for p in STAIRCASE_PARAMETERS]
    specs += [PROCESS_NOISE, *DEAD_ESTIMATE] if policy in ("kalman", "mmse", "mpc", "cautious") else []
    specs += [VARIANCE_WEIGHT] if policy == "mmse" else []
    specs += list(MPC_PARAMETERS) if policy == "mpc" else []
    specs += [OVERSHOOT_WEIGHT] if policy == "cautious" else []
    specs += [*RUN_PARAMETERS, *rig_parameters(scene).specs]
    return Parameters(specs).with_defaults(**defaults)


def build(scene: str, policy: str, staircase: bool, p: Parameters) -> Setup:
    """Plant, calibrated controller and reference of a physics scenario."""
    the_rig = rig(scene, p)
    cal = cached_calibration(the_rig).for_units(p.n_units)
    units = cal.agent_model()                           # the plant's FSM, output row in N or mm
    check_reachable(p, units.force_row)
    plant = PhysicsPlant(units, p.n_units, the_rig, sensor(p, p.latency_periods), p.n_threads,
                         p.dead_fraction, p.broadcast_loss, p.stuck_on_fraction, p.ambient_step_C, p.ambient_step_at,
                         p.get("load_step_kg") or 0.0, p.get("load_step_at") or 0, min(p.fascicles, p.n_units))
    if policy == "two-state":
        model = markov.two_state((cal.force_row[0] * cal.unit_output, cal.unit_output))
        estimator, horizon = estimate.PseudoInverse(model, p.n_units, known_broadcast_loss(p)), "one-step"
    else:
        # eq 17: per-unit variance from the manufacturing spread, plus the sensor noise
        model, r, dead_sd = dead_aware(p, units, tuple(v * cal.unit_output ** 2 for v in cal.force_row_variance))
        horizon = "K-step"
        estimator = estimate.Kalman(model, p.n_units, p.process_noise, r, sensor_variance=p.sensor_noise_sd ** 2,
                                    broadcast_loss=known_broadcast_loss(p), dead_prior_sd=dead_sd)
    estimator = estimate.compensating(estimator, known_latency(p, p.latency_periods))
    if policy == "mmse":
        policy_ = control.MeanSquare(model, p.variance_weight, known_broadcast_loss(p))
    elif policy == "mpc":
        policy_ = control.RecedingHorizon(model, p.mpc_horizon, p.mpc_variance_weight, p.transition_weight,
                                          broadcast_loss=known_broadcast_loss(p))
    elif policy == "cautious":
        policy_ = control.Cautious(model, p.overshoot_weight, known_broadcast_loss(p))
    else:
        policy_ = control.LookAhead(model, horizon, known_broadcast_loss(p))
    if not staircase:
        return Setup(plant, estimator, policy_, reference.Constant(p.y_ref), ISOMETRIC_STEPS, MONTECARLO_STEPS)
    if not p.y_ref_start < p.y_ref:
        raise ParameterError(f"parameter y_ref_start={p.y_ref_start:g} must lie below y_ref={p.y_ref:g}: "
                             "the staircase rises (SMA hysteresis makes these rigs sticky downward)")
    rise = (p.y_ref - p.y_ref_start) / (p.staircase_levels - 1)
    ref = reference.staircase(p.y_ref_start, rise, p.staircase_levels, p.level_steps)
    return Setup(plant, estimator, policy_, ref, p.staircase_levels * p.level_steps)


#: horizon of one isometric run (24 s at 0.4 s; sma-kalman's slowest of 1,000 runs settled
#: at step 36), and of a Monte Carlo: long enough that essentially every two-state run
#: settles (its slowest of 1,000 took 137 steps); settled runs retire
ISOMETRIC_STEPS, MONTECARLO_STEPS = 60, 300
Y_REF_N = Y_REF.replace(default=47.8, unit="N", help="the reference force y_ref (47.8 N: the paper's 30 "
                        "units of the default rig's calibrated 1.592 N unit force)")


def _scenario(name: str, scene: str, policy: str, y_ref: Param, description: str, staircase: bool = False,
              **defaults) -> Scenario:
    return Scenario(name, description, scenario_parameters(scene, policy, y_ref, staircase, **defaults),
                    lambda p: build(scene, policy, staircase, p))


def sma_two_state() -> Scenario:
    return _scenario("sma-two-state", "isometric", "two-state", Y_REF_N,
                     "policy 1 on the SMA physics: two-state model, algebraic inverse, one-step look-ahead, "
                     "isometric load cell")


def sma_kalman() -> Scenario:
    return _scenario("sma-kalman", "isometric", "kalman", Y_REF_N,
                     "policy 2 on the SMA physics: calibrated refractory model, Kalman filter, K-step "
                     "look-ahead, isometric load cell")


def sma_mmse() -> Scenario:
    return _scenario("sma-mmse", "isometric", "mmse", Y_REF_N,
                     "policy 2 with the variance-aware K-step look-ahead (minimum mean-square error) on the SMA "
                     "physics, isometric load cell")


def sma_mpc() -> Scenario:
    return _scenario("sma-mpc", "isometric", "mpc", Y_REF_N,
                     "policy 2 with receding-horizon stochastic MPC on the SMA physics, isometric load cell")


def sma_cautious() -> Scenario:
    return _scenario("sma-cautious", "isometric", "cautious", Y_REF_N,
                     "policy 2 with the overshoot-aware K-step look-ahead on the SMA physics, isometric load cell")


def sma_isotonic_staircase() -> Scenario:
    y_ref = Y_REF.replace(default=3.5, unit="mm", help="last (highest) level of the staircase: the load's lift")
    return _scenario("sma-isotonic-staircase", "isotonic", "kalman", y_ref,
                     "policy 2 lifting a 3 kg hanging load: load position (mm) tracks a rising staircase",
                     staircase=True, y_ref_start=0.5, level_steps=24)


def sma_spring_staircase() -> Scenario:
    y_ref = Y_REF.replace(default=44.0, unit="N", help="last (highest) level of the staircase: the load-cell force")
    return _scenario("sma-spring-staircase", "spring", "kalman", y_ref,
                     "policy 2 against a bias spring: load-cell force (N) tracks a rising staircase",
                     staircase=True, y_ref_start=28.0, level_steps=24)
