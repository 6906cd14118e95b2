"""The SMA physics plant: every unit's FSM switches a heater; MuJoCo carries the load.

Per control period (:meth:`PhysicsPlant.advance`):

1. the broadcast is applied: every unit draws its next FSM state (the same per-agent
   streams as :class:`~smamuscle.plant.MarkovPlant`); the heater is on in the
   contracting states, and the driver (:func:`~smamuscle.physics.sma.driver_current_A`:
   feed-forward plus feedback) holds a heated wire at ``hold_temperature_C`` with at most
   ``heater_current_A`` (``Rig.drive = "current"``, an ideal current source) or at most
   V/R(ξ, ε) (``"voltage"``: PWM from a fixed ``supply_voltage_V`` at full duty, R each
   wire's resistance at the start of each physics step,
   :func:`~smamuscle.physics.sma.wire_resistance_ohm`);
2. ``n_sub = control_period_s / physics_step_s`` physics steps run, each
   SMA step (thermal + phase + constitutive, :mod:`smamuscle.physics.sma`, strain from
   the MuJoCo tendon length) → actuator ctrl = wire tension → one MuJoCo step, for all
   runs at once on per-thread shards (:mod:`smamuscle.physics.shards`). A scene with
   no degree of freedom (isometric) has nothing for MuJoCo to integrate: its wires keep
   their length, so only the SMA steps run and MuJoCo computes the outputs once;
3. the output is read and passes the sensor (latency, additive Gaussian noise).

Every physics step also meters each wire's wear in place (:class:`_Meter`): its Joule
energy I² R(ξ) dt (:func:`~smamuscle.physics.sma.joule_power_W`, at the step's start ξ,
as the step applies it), whether its heater carries current (I > 0), its off → on
switches of the current (an actuation cycle: a new heating after the current was off;
every wire starts off) and its peak tension; :meth:`PhysicsPlant.wear` gives the totals
per run, retired runs included.

The controller sees nothing but that output, chosen by ``Rig.output`` (:data:`OUTPUTS`):
``"force"`` (default), the load-cell force in N (component along the wires, + when
they pull); ``"position"``, the load slide coordinate (sensor ``load_position``)
in **mm**, + toward the plate (= lift, wire contraction), 0 at the reference where
every wire has its rest length (the isotonic and spring scenes); or ``"angle"``, the
joint scene's hinge angle in **deg**, + = flexion. :meth:`PhysicsPlant.outputs` gives
every named sensor.

The bench scenes have one bundle of ``n_units`` wires; the joint scene two, the flexor
and the extensor, of ``n_units`` wires each. Each bundle has its own ensemble of units
and reads its own columns of the broadcast, bundle after bundle (``(n_runs, bundles ·
n_params)``); its wires follow the previous bundle's in every ``(n_runs, wires)`` array,
and faults strike each bundle alike (its first round(f·N) wires broken, its last
round(f·N) heaters stuck on).

The plant is frozen configuration, given by keyword (``agent_model``, ``n_units``,
:class:`Rig`, :class:`~smamuscle.plant.Sensor`, ``n_threads``, the
:class:`~smamuscle.physics.faults.FaultSchedule`, ``fascicles``), plus the runs since
:meth:`~PhysicsPlant.reset` (:class:`_Runs`, which the plant owns). The bundle's
geometry (:class:`~smamuscle.physics.bundle.BundleGeometry`: the compiled model, its
indices, the fascicles, the wire as installed) is derived from the configuration once
and cannot go stale. Each physics step of the wires is the pure kernel :func:`wire_step`.
"""
from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
from dataclasses import dataclass, field

import mujoco
import mujoco.batch
import numpy as np

from ..errors import PhysicsError
from ..markov import AgentModel
from ..plant import (
    BUNDLE_STREAMS,
    VARIABILITY,
    WEAR,
    MarkovPlant,
    Sensor,
    SensorReadings,
    subsystem_seeds,
)
from . import joint, mjcf, shards, sma
from .bundle import BundleGeometry, UserScene
from .faults import FaultSchedule
from .shards import Shard, Shards
from .wire import PER_UNIT_FIELDS, ZERO_CELSIUS_K, Variability, WireParams

#: Selectable measured outputs and their units (see the module docstring).
OUTPUTS = {"force": "N", "position": "mm", "angle": "deg"}
#: the scenes: the bench rigs (one bundle) and the joint (a flexor and an extensor)
SCENES = (*mjcf.SCENES, joint.SCENE)
#: closed-loop response time of the heater driver's feedback (s): about 10 physics steps
#: of a resistance-sensing driver, 5x faster than the wire's own thermal time constant
DRIVER_RESPONSE_S = 0.1
#: MuJoCo's recent warning texts. MuJoCo's default handler prints them and appends them to
#: MUJOCO_LOG.TXT in the current folder; a plant, once built, reports them in its errors
#: instead (unless the user installed a handler of their own).
MUJOCO_WARNINGS: collections.deque[str] = collections.deque(maxlen=16)


def capture_mujoco_warnings() -> None:
    """Collect MuJoCo's warnings in :data:`MUJOCO_WARNINGS`, unless a handler is installed."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(MUJOCO_WARNINGS.append)
#: NiTi's ultimate tensile strength (~1,400 MPa, F1140): a wire past it has diverged
ULTIMATE_STRESS_PA = 1.4e9
#: how the heater is driven (``Rig.drive``): an ideal current source limited to
#: ``heater_current_A``, or PWM switching ``supply_voltage_V`` (at most V/R(ξ, ε) rms)
DRIVES = ("current", "voltage")


@dataclass(frozen=True)
class Rig:
    """The physical set-up of a plant: scene, output, wire, drive and time steps (validated).

    ``control_period_s`` must be an integer multiple of ``physics_step_s``, which must lie
    below the scene's stable limit (checked by :class:`PhysicsPlant`). The defaults are the
    isometric rig's, and the physics parameters' defaults (:data:`smamuscle.physics.rigs.RIGS`
    sets the other rigs' own). Its 10 ms step was chosen for a scene with nothing to
    integrate: a rig on another scene, a user's among them, should set its own
    ``physics_step_s`` (the joint's 1 ms is a safe start; check it as
    :mod:`smamuscle.physics.convergence` does).

    ``drive`` (:data:`DRIVES`): ``"current"`` limits the driver's current to
    ``heater_current_A``; ``"voltage"`` switches ``supply_voltage_V`` (PWM, duty d gives
    the mean power d V²/R), so a wire takes at most V/R(ξ, ε) rms, its resistance at the
    start of each physics step (:func:`~smamuscle.physics.sma.wire_resistance_ohm`), and
    ``heater_current_A`` is not used.
    """

    scene: str | UserScene = "isometric"
    output: str = "force"
    wire: WireParams = WireParams()
    control_period_s: float = 0.4
    physics_step_s: float = 0.01
    heater_current_A: float = 0.2
    hold_temperature_C: float = 90.0
    variability: Variability = Variability()
    drive: str = "current"
    supply_voltage_V: float = 2.5
    joint_spring_N_m_per_rad: float = 0.0       # the joint scene's return spring on its hinge
    joint_pre_strain: float = joint.INSTALLED_STRAIN   # the joint scene's wires' strain at 0°

    def __post_init__(self):
        if not isinstance(self.scene, UserScene) and self.scene not in SCENES:
            raise ValueError(f"unknown scene {self.scene!r}; valid scenes: {', '.join(SCENES)}, or a "
                             "physics.bundle.UserScene of a model of your own")
        if isinstance(self.scene, UserScene) and self.output not in ("force", "angle"):
            raise ValueError(f"a user scene's output is its first bundle's load cell (output 'force') or its joint "
                             f"angle (output 'angle', a jointpos sensor named {joint.ANGLE_SENSOR!r}), got "
                             f"{self.output!r}; read the other sensors from PhysicsPlant.outputs()")
        if self.output not in OUTPUTS:
            raise ValueError(f"output must be one of {', '.join(map(repr, OUTPUTS))}, got {self.output!r}")
        if isinstance(self.scene, str) and (self.output == "angle") != (self.scene == joint.SCENE):
            raise ValueError(f"output 'angle' is the joint scene's, and the joint's output is its angle; "
                             f"got output {self.output!r} in scene {self.scene!r}")
        for name in ("control_period_s", "physics_step_s"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a finite number > 0 s, got {getattr(self, name)!r}")
        if not (np.isfinite(self.heater_current_A) and self.heater_current_A >= 0):
            raise ValueError(f"heater_current_A must be a finite number >= 0, got {self.heater_current_A!r}")
        if self.drive not in DRIVES:
            raise ValueError(f"drive must be one of {', '.join(map(repr, DRIVES))} (an ideal current source "
                             f"or PWM from a fixed supply voltage), got {self.drive!r}")
        if not (np.isfinite(self.supply_voltage_V) and self.supply_voltage_V > 0):
            raise ValueError(f"supply_voltage_V must be a finite number > 0 V (the PWM driver's supply; "
                             f"2.5 V drives 0.2 A through a hot 100 mm wire), got {self.supply_voltage_V!r}")
        spring = self.joint_spring_N_m_per_rad
        if not (np.isfinite(spring) and spring >= 0) or (spring and self.scene != joint.SCENE):
            raise ValueError(f"joint_spring_N_m_per_rad must be a finite number >= 0, and 0 but on the joint "
                             f"scene (a model of your own carries its springs), got {spring!r} on {self.scene}")
        pre = self.joint_pre_strain
        if not (np.isfinite(pre) and 0 < pre <= joint.MAX_PRE_STRAIN) or (
                pre != joint.INSTALLED_STRAIN and self.scene != joint.SCENE):
            raise ValueError(f"joint_pre_strain must be a strain in (0, {joint.MAX_PRE_STRAIN:g}], and the default "
                             f"{joint.INSTALLED_STRAIN:g} but on the joint scene (a model of your own sets its "
                             f"wires' pre-strain in physics.rigs.user_joint, a bench rig's wire file its "
                             f"pre_strain_percent), got {pre!r} on {self.scene}")
        ratio = self.control_period_s / self.physics_step_s
        n_sub = int(round(ratio))
        if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * ratio:
            raise ValueError(f"control_period_s = {self.control_period_s} s is not an integer multiple "
                             f"of the physics step {self.physics_step_s} s; choose e.g. "
                             f"{max(n_sub, 1) * self.physics_step_s:g} s")

    @property
    def n_sub(self) -> int:
        """Physics steps per control period."""
        return int(round(self.control_period_s / self.physics_step_s))

    @property
    def heats(self) -> bool:
        """Whether the driver can pass current at all (a current drive limited to 0 A cannot)."""
        return self.drive == "voltage" or self.heater_current_A > 0

    @property
    def output_unit(self) -> str:
        return OUTPUTS[self.output]

    def as_dict(self) -> dict:
        """Every setting the physics uses, by name (the wire's fields included): a stable,
        readable key (the calibration's). The drive's limit that does not apply is left out
        (``supply_voltage_V`` of a current drive, ``heater_current_A`` of a voltage drive),
        and so is the wire's rated stress, a limit the physics does not use."""
        wire = {k: v for k, v in self.wire.as_dict().items() if k != "rated_stress_Pa"}
        limit = ({"heater_current_A": self.heater_current_A} if self.drive == "current"
                 else {"supply_voltage_V": self.supply_voltage_V})
        scene = self.scene if isinstance(self.scene, str) else {"user model": self.scene.name,
                                                                 "bundles": list(self.scene.bundles),
                                                                 "sha256": self.scene.digest}
        return {"scene": scene, "output": self.output, "wire": wire,
                "control_period_s": self.control_period_s, "physics_step_s": self.physics_step_s,
                "drive": self.drive, **limit, "hold_temperature_C": self.hold_temperature_C,
                "variability": vars(self.variability),
                **({"joint_spring_N_m_per_rad": self.joint_spring_N_m_per_rad} if self.joint_spring_N_m_per_rad
                   else {}),
                **({"joint_pre_strain": self.joint_pre_strain} if self.joint_pre_strain != joint.INSTALLED_STRAIN
                   else {})}


@dataclass(frozen=True)
class _Wear:
    """Per-wire totals since reset ``(n_runs, n_units)``: Joule energy, physics steps with
    current, off → on switches of the current and peak tension; whether the current was on
    at the last step, and the energy of the last control period."""

    energy_J: np.ndarray
    on_steps: np.ndarray
    cycles: np.ndarray
    peak_tension_N: np.ndarray
    heater_on: np.ndarray
    period_energy_J: np.ndarray

    @classmethod
    def start(cls, tension_N: np.ndarray) -> _Wear:
        """Nothing heated yet; the peak starts at the installed tension."""
        shape = tension_N.shape
        return cls(np.zeros(shape), np.zeros(shape, np.int64), np.zeros(shape, np.int64), tension_N.copy(),
                   np.zeros(shape, bool), np.zeros(shape))

    def take(self, rows) -> _Wear:
        return _Wear(*(getattr(self, f.name)[rows] for f in dataclasses.fields(self)))

    def per_run(self, area_m2, steps: int) -> dict:
        """The :data:`~smamuscle.plant.WEAR` values of each run, ``steps`` physics steps after reset."""
        return {"joule_energy_J": self.energy_J.sum(axis=1),
                "heater_on_fraction": self.on_steps.sum(axis=1) / max(steps * self.on_steps.shape[1], 1),
                "actuation_cycles_mean": self.cycles.mean(axis=1), "actuation_cycles_max": self.cycles.max(axis=1),
                "peak_stress_MPa": (self.peak_tension_N / area_m2).max(axis=1) * 1e-6}


class _Meter:
    """A block's wear over one control period, accumulated in place at every physics step
    with as few passes over the wires as can be: the plant's speed matters."""

    def __init__(self, wires: _Wires, heated: np.ndarray):
        wear, shape = wires.wear, heated.shape
        self.params, self.wear = wires.params, wear
        # I² R(ξ) with R linear in ξ: the sums of I² and I² ξ, weighed by R at the end
        self.current_squared, self.squared_xi, self.scratch = np.zeros(shape), np.zeros(shape), np.empty(shape)
        # current flows at most in the wires heated this period, and almost always in all of
        # them: such a step is one count (``steady``); any other is metered wire by wire
        self.heated = heated
        self.n_heated, self.steady = int(np.count_nonzero(self.heated)), 0
        self.was_on, self.buffers = wear.heater_on, (np.empty(shape, bool), np.empty(shape, bool))
        self.on_steps, self.switches = np.zeros(shape, np.int64), np.zeros(shape, np.int64)
        self.peak = wear.peak_tension_N.copy()

    def heat(self, current_A: np.ndarray, martensite_fraction: np.ndarray) -> None:
        """One step's current, with ξ at its start (as ``sma.step`` heats): I², on (I > 0), off → on."""
        if not self.n_heated:                   # no current anywhere
            self.was_on = self.heated
            return
        squared = np.multiply(current_A, current_A, out=self.scratch)
        self.current_squared += squared
        squared *= martensite_fraction
        self.squared_xi += squared
        on = np.greater(current_A, 0.0, out=self.buffers[self.was_on is self.buffers[0]])
        if np.count_nonzero(on) == self.n_heated:               # on in exactly the heated wires
            self.steady += 1
            on = self.heated
            if self.was_on is on:
                return
        else:
            self.on_steps += on
        self.switches += on > self.was_on
        self.was_on = on

    def load(self, tension_N: np.ndarray) -> None:
        np.maximum(self.peak, tension_N, out=self.peak)

    def total(self, dt_s: float) -> _Wear:
        """The totals at the end of the period: the energy is ``sma.joule_power_W``'s I² R(ξ)
        (at 1 A, R(ξ); R(1) − R(0) weighs the sum of I² ξ)."""
        w = self.wear
        austenite, martensite = (sma.joule_power_at_W(self.params, xi, 1.0) for xi in (0.0, 1.0))
        period = (austenite * self.current_squared + (martensite - austenite) * self.squared_xi) * dt_s
        return _Wear(w.energy_J + period, w.on_steps + self.on_steps + self.steady * self.heated,
                     w.cycles + self.switches, self.peak, self.was_on, period)


@dataclass(frozen=True)
class _Wires:
    """The wires of a block of runs: parameters (per-unit rows), SMA state, tensions and wear."""

    params: WireParams
    state: sma.SMAState
    tension_N: np.ndarray
    wear: _Wear

    @property
    def n_runs(self) -> int:
        return self.tension_N.shape[0]

    def take(self, rows) -> _Wires:
        return _Wires(_take(self.params, rows), self.state.take(rows), self.tension_N[rows], self.wear.take(rows))


@dataclass
class _Runs:
    """The runs since the last :meth:`PhysicsPlant.reset`, owned by the plant: the units' FSMs
    (one ensemble per bundle), the wires on their shards, the runs' positions since reset,
    wear, clock and sensor."""

    units: tuple[MarkovPlant, ...]
    shards: Shards[_Wires]
    ids: np.ndarray
    wear: dict[str, np.ndarray]
    time_s: float = 0.0
    period: int = 0
    sensor: SensorReadings | None = None

    @property
    def readings(self) -> SensorReadings:
        assert self.sensor is not None, "the sensor is read after reset() has set it"
        return self.sensor


def wire_step(params: WireParams, state: sma.SMAState, heater_on: np.ndarray, strain: np.ndarray,
              rig: Rig) -> tuple[np.ndarray, sma.SMAState, np.ndarray]:
    """One physics step of a block of wires, a pure function of the wires (``params``,
    ``state``), the heater command and the strain the geometry gives: the driver's current
    (:func:`~smamuscle.physics.sma.driver_current_A`, limited to ``heater_current_A`` where
    heated, or to V/R(ξ, ε) at the step's start for a voltage drive), then the SMA step
    (:func:`~smamuscle.physics.sma.step`). Returns (current A, new state, tension N)."""
    if rig.drive == "voltage":
        limit = np.divide(rig.supply_voltage_V, sma.wire_resistance_ohm(params, state.martensite_fraction, strain))
        limit *= heater_on
    else:
        limit = rig.heater_current_A * heater_on
    current = sma.driver_current_A(params, state.temperature_K, state.martensite_fraction,
                                   rig.hold_temperature_C + ZERO_CELSIUS_K, limit, DRIVER_RESPONSE_S,
                                   rig.physics_step_s)
    state, tension = sma.step(params, state, current, strain, rig.physics_step_s)
    return current, state, tension


@dataclass(frozen=True, kw_only=True)
class PhysicsPlant:
    """Bundles of ``n_units`` SMA wires in a MuJoCo scene, under the FSM ``agent_model``; see
    the module docstring.

    It composes the frozen :class:`~smamuscle.physics.bundle.BundleGeometry` (derived from
    the configuration once), the :class:`~smamuscle.physics.faults.FaultSchedule`, the pure
    wire kernel :func:`wire_step`, and the runs since :meth:`reset` (:class:`_Runs`).

    ``n_threads``: the runs are split into at most this many shards (of at least
    :data:`~smamuscle.physics.shards.MIN_RUNS_PER_THREAD` runs each), each stepped by its
    own thread on its own single-threaded Batch; fewer runs share one Batch on MuJoCo's own
    ``n_threads`` threads. Results do not depend on it. In NumPy the shards' wire steps
    share one GIL, so more than two to four threads do not help; compiled, they release it.
    """

    agent_model: AgentModel
    n_units: int = 50
    rig: Rig = Rig()
    sensor: Sensor = Sensor()
    n_threads: int = 2
    faults: FaultSchedule = FaultSchedule()
    fascicles: int = 0              # MuJoCo tendons the wires are grouped into (0: automatic, BundleGeometry.build)
    _runs: _Runs | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        capture_mujoco_warnings()
        if isinstance(self.n_threads, bool) or int(self.n_threads) != self.n_threads or self.n_threads < 1:
            raise ValueError(f"n_threads must be an integer >= 1 (the number of cores to use), "
                             f"got {self.n_threads!r}")
        bundle, step_kg = self.bundle, self.faults.load_step_kg
        if self.rig.output == "angle" and self._angle_adr < 0:
            raise ValueError(f"output 'angle' needs a jointpos sensor named {joint.ANGLE_SENSOR!r} on the driven "
                             f"joint; {self.rig.scene} has none (add <jointpos name=\"{joint.ANGLE_SENSOR}\" "
                             "joint=\"...\"/> to its <sensor>)")
        if step_kg and self.rig.scene != "isotonic" and self.rig.output != "angle":
            raise ValueError(f"load_step_kg needs the isotonic rig's hanging load or a joint's link; scene "
                             f"{self.rig.scene!r} has neither")
        if step_kg and bundle.model.body_mass[self._load_body] + step_kg <= 0:
            raise ValueError(f"load_step_kg={step_kg:g} would leave no load "
                             f"({bundle.model.body_mass[self._load_body]:.3g} kg)")
        if self.rig.output == "position" and bundle.index.position_sensor_adr < 0:
            raise ValueError(f"output 'position' needs a load slide; scene {self.rig.scene!r} has none "
                             "(use output='force', or the isotonic or spring scene)")
        limit = bundle.stable_step_s
        if self.rig.physics_step_s >= limit:
            raise ValueError(f"physics_step_s={self.rig.physics_step_s:g} s is past the stable limit "
                             f"{limit * 1e3:.2f} ms of scene {self.rig.scene!r} (2/ω of its fastest mode, "
                             f"{bundle.fastest_mode_rad_s:.0f} rad/s, the load on austenite wires and springs); "
                             f"use physics_step_s below {limit:.4g} s")

    @functools.cached_property
    def bundle(self) -> BundleGeometry:
        """The bundle in its scene, derived from the configuration once."""
        return BundleGeometry.build(self.rig.scene, self.rig.wire, self.n_units,
                                    physics_step_s=self.rig.physics_step_s, fascicles=self.fascicles,
                                    joint_spring_N_m_per_rad=self.rig.joint_spring_N_m_per_rad,
                                    joint_pre_strain=self.rig.joint_pre_strain)

    @property
    def output_unit(self) -> str:
        """Unit of :meth:`measure`: ``"N"`` (force), ``"mm"`` (position) or ``"deg"`` (angle)."""
        return self.rig.output_unit

    @property
    def control_period_s(self) -> float:
        return self.rig.control_period_s

    @property
    def n_sub(self) -> int:
        return self.rig.n_sub

    @property
    def _run(self) -> _Runs:
        if self._runs is None:
            raise RuntimeError("PhysicsPlant: call reset(seeds) before stepping or reading the plant")
        return self._runs

    # --- the Plant protocol -------------------------------------------------------

    def reset(self, seeds):
        if self._runs is not None:
            self._runs.shards.close()
        units = tuple(MarkovPlant(self.agent_model, self.n_units, broadcast_loss=self.faults.broadcast_loss)
                      for _ in self.bundle.names)
        per_bundle = self._bundle_seeds(seeds)
        for ensemble, bundle_seeds in zip(units, per_bundle):
            ensemble.reset(bundle_seeds)
        params = self._draw_wires(per_bundle)
        blocks = Shards.split(len(seeds), self.n_threads)
        shards = Shards(self.bundle.model, [self._installed(_take(params, b)) for b in blocks], self.n_threads)
        for shard in shards.shards:
            self._settle(shard)
        run = _Runs(units, shards, np.arange(len(seeds)), {k: np.zeros(len(seeds)) for k in WEAR})
        object.__setattr__(self, "_runs", run)
        self._tally_wear()
        run.sensor = SensorReadings(self.sensor, seeds, self.true_output())

    def advance(self, broadcast_params):
        run, faults = self._run, self.faults
        n_params, bundles = len(self.agent_model.parameter_names), len(self.bundle.names)
        broadcast_params = np.asarray(broadcast_params, dtype=float)
        if broadcast_params.shape != (run.shards.n_active, bundles * n_params):
            raise ValueError(f"PhysicsPlant.advance: the broadcast must be (runs, bundles · parameters) = "
                             f"({run.shards.n_active}, {bundles * n_params}): {n_params} parameters "
                             f"{self.agent_model.parameter_names} for each of the bundles {self.bundle.names}, "
                             f"got shape {broadcast_params.shape}")
        ambient_K, load_kg = faults.ambient_change_K(run.period), faults.load_change_kg(run.period)
        if ambient_K:
            self._change_ambient(ambient_K)
        if load_kg:
            self._change_load(load_kg)
        run.period += 1
        for b, ensemble in enumerate(run.units):
            ensemble.advance(broadcast_params[:, b * n_params:(b + 1) * n_params])
        heater_on = self.agent_model.heater_mask[self.unit_states()]
        for columns in self._fault_columns(faults.n_stuck(self.n_units), first=False):
            heater_on[:, columns] = True
        run.shards.run(lambda shard, first: self._step_shard(shard, heater_on[first:first + shard.active.size],
                                                             first))
        run.time_s += self.control_period_s
        self._tally_wear()
        self._check_health()
        run.readings.push(self.true_output())

    def measure(self):
        return self._run.readings.read()

    def counts(self):
        """True counts per state ``(n_runs, m)``, of each bundle side by side ``(n_runs, bundles · m)``."""
        return np.concatenate([ensemble.counts() for ensemble in self._run.units], axis=1)

    def unit_states(self):
        """FSM state of every unit ``(n_runs, n_units)``, bundle after bundle."""
        return np.concatenate([ensemble.unit_states() for ensemble in self._run.units], axis=1)

    def keep(self, runs):
        run = self._run
        n_active = run.shards.n_active
        runs = np.asarray(runs)
        if runs.dtype == bool:
            if runs.shape != (n_active,):
                raise ValueError(f"PhysicsPlant.keep: a mask needs one entry per run ({n_active}), "
                                 f"got shape {runs.shape}")
            runs = np.flatnonzero(runs)
        runs = runs.astype(np.intp).reshape(-1)
        if np.any(np.diff(runs) <= 0) or (runs.size and (runs[0] < 0 or runs[-1] >= n_active)):
            raise ValueError(f"PhysicsPlant.keep: give the runs to keep as increasing positions in "
                             f"0..{n_active - 1} (a subset in order, e.g. np.flatnonzero(mask))")
        for ensemble in run.units:
            ensemble.keep(runs)
        run.shards.keep(runs)
        run.readings.keep(runs)
        run.ids = run.ids[runs]

    # --- the PhysicalPlant protocol: what observers may read -----------------------

    @property
    def time_s(self) -> float:
        """Simulated time since :meth:`reset`."""
        return self._run.time_s

    @property
    def shards(self) -> Shards:
        return self._run.shards

    @property
    def sma_state(self) -> sma.SMAState:
        """SMA state of every active run's wires, ``(n_runs, n_units)`` per field."""
        return sma.SMAState.concatenate([shard.state.state for shard in self.shards.shards])

    @property
    def tension_N(self) -> np.ndarray:
        """Wire tensions ``(n_runs, n_units)`` (N), as sent to the actuators."""
        return self.shards.gather(lambda s: s.state.tension_N)

    def period_data(self, name: str) -> np.ndarray:
        """MjData field ``name`` of every active run at the end of the last control period,
        ``(n_runs, ...)``; one of :data:`~smamuscle.physics.shards.PERIOD_FIELDS`."""
        return self.shards.gather(lambda s: s.period_data[name])

    @property
    def wires_per_run(self) -> int:
        """The wires of one run, every bundle's."""
        return int(self.bundle.fascicle_of.size)

    def block_runs(self, n_threads: int | None = None) -> int:
        """The runs a Monte Carlo block should hold on ``n_threads`` (default :attr:`n_threads`):
        :data:`~smamuscle.physics.shards.BLOCK_WIRES_PER_THREAD` wires a thread, at least
        :data:`~smamuscle.physics.shards.MIN_RUNS_PER_THREAD` runs (one shard a thread)."""
        per_thread = max(shards.MIN_RUNS_PER_THREAD, shards.BLOCK_WIRES_PER_THREAD // self.wires_per_run)
        return per_thread * (n_threads or self.n_threads)

    def unit_signals(self) -> dict:
        """Per-unit physics ``(n_runs, n_units)``: temperature, martensite fraction, tension,
        and the mean Joule power over the last control period (0 before the first)."""
        state = self.sma_state
        return {"temperature_C": state.temperature_K - ZERO_CELSIUS_K,
                "martensite_fraction": state.martensite_fraction,
                "tension_N": self.tension_N,
                "power_W": self.shards.gather(lambda s: s.state.wear.period_energy_J) / self.control_period_s}

    def wear(self) -> dict:
        """Per run since :meth:`reset`, retired runs included (in the order of the seeds):
        :data:`~smamuscle.plant.WEAR` (see the module docstring), each ``(runs,)``."""
        return {k: v.copy() for k, v in self._run.wear.items()}

    def bundle_geometry(self) -> dict:
        """Wire end points ``(n_runs, n_units, 3)`` (m) and the hook pose (``(n_runs, 3)``, wxyz)."""
        xpos, index = self.period_data("site_xpos"), self.bundle.index
        hook = index.hook_body_id
        wires = self.bundle.fascicle_of                        # a fascicle's wires are drawn along its tendon
        return {"wire_start": xpos[:, self.bundle.site_ids("origin")[wires]],
                "wire_end": xpos[:, self.bundle.site_ids("insertion")[wires]],
                "hook_position": self.period_data("xpos")[:, hook],
                "hook_quat": self.period_data("xquat")[:, hook]}

    @property
    def bundle_names(self) -> tuple[str, ...]:
        return self.bundle.names

    def bundle_static(self) -> dict:
        """Geometry that never moves: wire radius, colour range and, in the built-in scenes, the
        anchor (the bench's plate, the joint's upper arm), the box of the part the wires pull
        (the hook; the link, ``hook_box_center`` in its frame) and the joint's pulley on it
        (``pulley_radius_m``, ``pulley_half_length_m``, its axis the frame's y)."""
        m, index, wire = self.bundle.model, self.bundle.index, self.rig.wire
        is_joint = self.rig.scene == joint.SCENE
        plate, hook = ((mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name) for name in joint.DRAWN_GEOMS)
                       if is_joint else (index.plate_geom_id, index.hook_geom_id))
        static = {"wire_radius_m": float(np.mean(wire.diameter_m)) / 2,
                  "temperature_range_C": (wire.ambient_temperature_K - ZERO_CELSIUS_K, self.rig.hold_temperature_C)}
        if plate < 0 or hook < 0:                  # a user's model: its wires only
            return static
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        static.update(anchor_position=data.geom_xpos[plate].copy(), anchor_box_half_size=m.geom_size[plate].copy(),
                      hook_box_half_size=m.geom_size[hook].copy(), hook_box_center=np.zeros(3))
        if is_joint:                         # the link, a capsule along its x axis, drawn as its bounding box
            radius, half_length = m.geom_size[hook][:2]
            pulley = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, joint.PULLEY)
            static.update(hook_box_half_size=np.array([half_length + radius, radius, radius]),
                          hook_box_center=m.geom_pos[hook].copy(), pulley_radius_m=float(m.geom_size[pulley][0]),
                          pulley_half_length_m=float(m.geom_size[pulley][1]))
        return static

    # --- internals ----------------------------------------------------------------

    def true_output(self) -> np.ndarray:
        """The selected output now (load cell in N, load slide in mm, joint angle in deg),
        active runs only."""
        name = {"force": f"{self.bundle.names[0]}_N", "position": "position_mm", "angle": "angle_deg"}
        return self.outputs()[name[self.rig.output]]

    def outputs(self) -> dict[str, np.ndarray]:
        """The plant's named sensors now, ``(n_runs,)`` each, active runs only: every bundle's
        load cell ``<bundle>_N`` (its pull), and the load slide ``position_mm`` (isotonic,
        spring) or the joint angle ``angle_deg`` (+ = flexion)."""
        data = self.period_data("sensordata")
        named = {f"{name}_N": data[:, index.load_cell_adr] for name, index in zip(self.bundle.names,
                                                                                    self.bundle.indices)}
        if self.bundle.index.position_sensor_adr >= 0:
            named["position_mm"] = data[:, self.bundle.index.position_sensor_adr] * 1e3      # m -> mm
        if self._angle_adr >= 0:
            named["angle_deg"] = np.degrees(data[:, self._angle_adr])
        return named

    @functools.cached_property
    def _angle_adr(self) -> int:
        model = self.bundle.model
        sensor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, joint.ANGLE_SENSOR)
        return int(model.sensor_adr[sensor]) if sensor >= 0 else -1

    def _bundle_seeds(self, seeds) -> list:
        """The seeds of each bundle's units and wires: the run seeds themselves for one bundle,
        else child b of the runs' :data:`~smamuscle.plant.BUNDLE_STREAMS` for bundle b."""
        if len(self.bundle.names) == 1:
            return [seeds]
        parent = subsystem_seeds(seeds, BUNDLE_STREAMS)
        return [subsystem_seeds(parent, b) for b in range(len(self.bundle.names))]

    def _draw_wires(self, per_bundle: list) -> WireParams:
        """Each run's wires, bundle after bundle, from its bundles' variability streams."""
        variability = self.rig.variability
        normals = [[variability.normals(np.random.default_rng(s), (self.n_units,))
                    for s in subsystem_seeds(seeds, VARIABILITY)] for seeds in per_bundle]     # [bundle][run]
        z = np.stack([np.concatenate(run, axis=-1) for run in zip(*normals)], axis=1)   # (3, n_runs, wires)
        wire = self.bundle.wire                            # a nominal wire given per unit: the same for each bundle
        wire = wire.replace(**{name: np.tile(np.broadcast_to(getattr(wire, name), (self.n_units,)), len(per_bundle))
                               for name in PER_UNIT_FIELDS if np.ndim(getattr(wire, name))})
        return wire.varied(variability, *z)

    def _tally_wear(self) -> None:
        """The active runs' wear totals, at their positions since reset (a retired run keeps
        the totals of its last period)."""
        run, steps = self._run, self._run.period * self.n_sub
        parts = [s.state.wear.per_run(s.state.params.area_m2, steps) for s in self.shards.shards]
        for k in WEAR:
            run.wear[k][run.ids] = np.concatenate([p[k] for p in parts])

    @functools.cached_property
    def _load_body(self) -> int:
        """The body a load step adds to: the isotonic rig's hanging load, or a joint's link, the
        body of the joint its angle sensor measures (the mass at the link's centre, so the
        torque grows by Δm g r_c cos θ)."""
        if self.rig.output != "angle":
            return self.bundle.index.load_body_id
        model = self.bundle.model
        sensor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, joint.ANGLE_SENSOR)
        return int(model.jnt_bodyid[model.sensor_objid[sensor]])

    def _change_load(self, step_kg: float) -> None:
        """Add ``step_kg`` to the load of every run (MuJoCo's per-simulation mass)."""
        load = self._load_body
        for shard in self.shards.shards:
            mass = shard.batch.expand("body_mass")
            if np.any(mass[:, load] + step_kg <= 0):
                raise ValueError(f"load_step_kg={step_kg:g} would leave no load (it is {mass[0, load]:.3g} kg)")
            mass[:, load] += step_kg
            shard.batch.set_const()

    def _change_ambient(self, step_K: float) -> None:
        """The air around every wire warms or cools by ``step_K``; the wires keep their
        installation temperature (the reference of their thermal strain)."""
        for shard in self.shards.shards:
            wires = shard.state
            params = wires.params.replace(ambient_temperature_K=wires.params.ambient_temperature_K + step_K,
                                          installation_temperature_K=wires.params.reference_temperature_K)
            shard.state = dataclasses.replace(wires, params=params)

    def _installed(self, params: WireParams) -> _Wires:
        """Wires relaxed at ambient at the reference, as installed; broken ones carry nothing."""
        state, tension = self.bundle.installed(params)
        for columns in self._fault_columns(self.faults.n_dead(self.n_units), first=True):
            tension[:, columns] = 0.0
        return _Wires(params, state, tension, _Wear.start(tension))

    def _fault_columns(self, count: int, first: bool) -> list[slice]:
        """The first (broken wires) or last (stuck heaters) ``count`` wire columns of every
        bundle; none for a count of 0."""
        bundles = [self.bundle.columns(b) for b in range(len(self.bundle.names))] if count else []
        return [slice(c.start, c.start + count) if first else slice(c.stop - count, c.stop) for c in bundles]

    def _settle(self, shard: Shard) -> None:
        """Write the relaxed tensions and make the outputs consistent with them."""
        bundle = self.bundle
        shard.fields["ctrl"][:, _as_slice(bundle.actuator_ids)] = bundle.tendon_tension(shard.state.tension_N)
        shard.batch.forward()
        shard.read_period_data()

    def _step_shard(self, shard: Shard[_Wires], heater_on: np.ndarray, first_row: int) -> None:
        """The ``n_sub`` physics steps of one shard (called in a worker thread): the wire
        kernel (:func:`wire_step`) at the strain of the current tendon lengths, the meter,
        then the tensions to MuJoCo and one MuJoCo step. A bundle that cannot move keeps its
        strain, and MuJoCo computes its outputs once, from the final tensions."""
        rig, bundle, wires = self.rig, self.bundle, shard.state
        rows, ids = (slice(None), None) if shard.everyone else (shard.active, shard.active)
        length, ctrl = shard.fields["ten_length"], shard.fields["ctrl"]
        tendons, actuators = _as_slice(bundle.tendon_ids), _as_slice(bundle.actuator_ids)
        params, state, tension = wires.params, wires.state, wires.tension_N
        inverse_length = np.reciprocal(params.length_m)        # once per period, not per step
        strain = bundle.strain(length[rows, tendons], params, inverse_length)
        dead = self._fault_columns(self.faults.n_dead(self.n_units), first=True)
        # one shard's NumPy wire step at a time, while the other steps MuJoCo; compiled (with
        # h(T): a constant h keeps its thermal step in NumPy), it releases the GIL, and the
        # shards step their wires side by side
        compiled = sma.compiled() and params.convection_W_m2K is None
        turn = contextlib.nullcontext() if compiled else self.shards.numpy_turn
        meter = _Meter(wires, heater_on & rig.heats)
        for k in range(rig.n_sub):
            with turn:
                if bundle.moves and k:
                    strain = bundle.strain(length[rows, tendons], params, inverse_length)
                start_xi = state.martensite_fraction
                current, state, tension = wire_step(params, state, heater_on, strain, rig)
                meter.heat(current, start_xi)
                for columns in dead:
                    tension[:, columns] = 0.0       # broken wires carry nothing
                meter.load(tension)
                if bundle.moves:
                    ctrl[rows, actuators] = bundle.tendon_tension(tension)
            if bundle.moves:
                self._mujoco_step(shard, ids, first_row, k)
        if not bundle.moves:                    # the outputs of the final tensions
            ctrl[rows, actuators] = bundle.tendon_tension(tension)
            shard.batch.forward(ids=ids)
        shard.state = _Wires(params, state, tension, meter.total(rig.physics_step_s))
        shard.read_period_data()

    def _mujoco_step(self, shard: Shard, ids, first_row: int, k: int) -> None:
        try:
            shard.batch.step(ids=ids, stage=mujoco.mjtStage.mjSTAGE_VEL)
        except mujoco.batch.SimulationError as failure:
            run = first_row + int(np.flatnonzero(shard.active == failure.ids[0])[0])
            raise PhysicsError(f"MuJoCo failed near t = {self.time_s + k * self.rig.physics_step_s:.3f} s "
                               f"in run position {run}: {shard.batch.error(int(failure.ids[0]))}") from None

    def _check_health(self):
        self._check_divergence()
        warning = self.shards.first_warning()
        if warning is not None:
            run, kind, info = warning
            where = ""
            if kind == mujoco.mjtWarning.mjWARN_BADCTRL:   # lastinfo is the actuator
                tendon = int(np.flatnonzero(self.bundle.actuator_ids == info)[0])
                where = f", unit {int(self.bundle.fascicle_starts[tendon])}"
            text = f": {MUJOCO_WARNINGS[-1].strip()}" if MUJOCO_WARNINGS else ""
            raise PhysicsError(f"MuJoCo warning {kind.name} by t = {self.time_s:.3f} s "
                               f"in run position {run}{where}{text}")

    def _check_divergence(self):
        """A wire whose temperature or tension left the physical range names itself."""
        state, tension = self.sma_state, self.tension_N
        wire = self.rig.wire
        checks = (("wire temperature", state.temperature_K, "K",
                   lambda T: np.isfinite(T) & (T > 0.0) & (T < 2000.0)),
                  ("wire tension", tension, "N",
                   lambda t: np.isfinite(t) & (t <= ULTIMATE_STRESS_PA * float(np.max(wire.area_m2)) * 1.2)))
        for quantity, values, unit, ok in checks:
            bad = ~ok(values)
            if bad.any():
                run, unit_index = np.argwhere(bad)[0]
                raise PhysicsError(f"the physics diverged: {quantity} {values[run, unit_index]:.4g} {unit} at "
                                   f"t = {self.time_s:.3f} s in run position {run}, unit {unit_index} "
                                   f"(physics_step_s={self.rig.physics_step_s:g} s; try a smaller one)")


def _take(params: WireParams, rows) -> WireParams:
    """The wires of some runs (rows of the per-unit fields)."""
    return params.replace(**{f: np.asarray(getattr(params, f))[rows]
                             for f in PER_UNIT_FIELDS if np.ndim(getattr(params, f))})


def _as_slice(ids: np.ndarray) -> slice:
    """Contiguous ascending ids as a slice (a view instead of a fancy-index copy)."""
    if not np.array_equal(ids, np.arange(ids[0], ids[0] + ids.size)):
        raise ValueError("the muscle's tendons and actuators must be numbered contiguously")
    return slice(int(ids[0]), int(ids[0]) + ids.size)
