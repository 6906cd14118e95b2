"""The SMA physics plant: every unit's FSM switches a heater; MuJoCo carries the load.

Per control period (:meth:`PhysicsPlant.advance`):

1. the broadcast is applied: every unit draws its next FSM state (the same per-agent
   streams as :class:`~smamuscle.plant.MarkovPlant`); the heater is on in the
   contracting states at ``heater_current_A``, and the driver's resistance feedback
   holds a heated wire at ``hold_temperature_C``;
2. ``n_sub = control_period_s / physics_step_s`` physics steps run, each
   SMA step (thermal + phase + constitutive, :mod:`smamuscle.sma`, strain from the
   MuJoCo tendon length) → actuator ctrl = wire tension → one MuJoCo step, for all
   runs at once: the runs are split into up to ``n_threads`` contiguous shards (at
   least :data:`MIN_RUNS_PER_THREAD` runs each), each on its own single-threaded
   :class:`mujoco.batch.Batch` and stepped in its own thread (MuJoCo releases the GIL,
   so on two cores one shard's SMA NumPy overlaps the other's MuJoCo step); a single
   shard uses MuJoCo's own ``n_threads`` threads. Per-run results do not depend on the
   split;
3. the measured output is read, optionally delayed and with additive Gaussian noise.

The controller sees nothing but that output, chosen by ``output`` (:data:`OUTPUTS`):
``"force"`` (default), the load-cell force in N (component along the wires, + when
they pull); or ``"position"``, the load slide coordinate (sensor ``load_position``)
in **mm**, + toward the plate (= lift, wire contraction), 0 at the reference where
every wire has its rest length. Only the isotonic and spring scenes have a slide.
``sensor_noise_sd_N`` is in the output's units (N or mm).
"""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field

import mujoco
import mujoco.batch
import numpy as np

from . import ensemble, mjcf, sma
from .markov import AgentModel
from .plant import SENSOR_NOISE, VARIABILITY, MarkovPlant, subsystem_seeds
from .wire import PER_UNIT_FIELDS, ZERO_CELSIUS_K, WireParams

#: Selectable measured outputs and their units (see the module docstring).
OUTPUTS = {"force": "N", "position": "mm"}
POSITION_SENSOR = "load_position"
#: proportional band of the heater driver's temperature hold (K)
HOLD_BAND_K = 2.0


@dataclass(frozen=True)
class Variability:
    """Per-unit manufacturing spread, drawn from each run's seed.

    Diameter (1.5 %) and transformation temperatures (2 K): see
    :meth:`WireParams.with_variability`. Length: a unit's wire of length ℓ_i mounted
    between anchors L_rest apart carries the strain pre_strain + (L − ℓ_i)/ℓ_i, so its
    spread is a spread of pre-strain. Wires tensioned on a jig before crimping land
    within about ±0.02 mm of 100 mm (``length_cv`` 0.02 %, ±40 % of the 0.05 %
    pre-strain); cut-to-length wires (±0.5 mm) would leave most units slack or overloaded.
    """

    diameter_cv: float = 0.015
    length_cv: float = 0.0002
    temperature_sd_K: float = 2.0

    @classmethod
    def none(cls) -> "Variability":
        return cls(0.0, 0.0, 0.0)


@dataclass
class PhysicsPlant:
    """N SMA wires in a MuJoCo scene, under the FSM ``agent_model``; see module docstring.

    ``n_threads``: the runs are split into this many shards, each stepped by its own thread
    on its own single-threaded Batch. Results do not depend on it. The shards' NumPy parts
    share one GIL, so more than two to four threads do not help.
    """

    agent_model: AgentModel
    n_units: int = 50
    scene: str = "isometric"
    wire: WireParams = field(default_factory=WireParams)
    control_period_s: float = 1.2
    physics_step_s: float = 0.002
    variability: Variability = field(default_factory=Variability)
    sensor_noise_sd_N: float = 0.0
    sensor_latency_periods: int = 0
    heater_current_A: float = 0.17
    hold_temperature_C: float = 90.0
    n_threads: int = 2
    output: str = "force"

    def __post_init__(self):
        if self.output not in OUTPUTS:
            raise ValueError(f"output must be one of {', '.join(map(repr, OUTPUTS))}, got {self.output!r}")
        ratio = self.control_period_s / self.physics_step_s
        self.n_sub = int(round(ratio))
        if self.n_sub < 1 or abs(ratio - self.n_sub) > 1e-9 * ratio:
            raise ValueError(f"control_period_s = {self.control_period_s} s is not an integer multiple "
                             f"of the physics step {self.physics_step_s} s; choose e.g. "
                             f"{max(self.n_sub, 1) * self.physics_step_s:g} s")
        if self.sensor_noise_sd_N < 0 or self.sensor_latency_periods < 0:
            raise ValueError("sensor_noise_sd_N and sensor_latency_periods must be >= 0")
        if self.n_threads < 1:
            raise ValueError(f"n_threads must be >= 1 (the number of cores to use), got {self.n_threads}")
        self.model = mjcf.build_model(self.scene, self.n_units, float(np.mean(self.wire.length_m)),
                                      timestep_s=self.physics_step_s)
        self.index = mjcf.BundleIndex.from_model(self.model)
        if self.output == "force":
            self._output_adr, self._output_scale = self.index.load_cell_adr, 1.0
        else:
            sensor = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, POSITION_SENSOR)
            if sensor < 0:
                raise ValueError(f"output 'position' needs a load slide; scene {self.scene!r} has none "
                                 "(use output='force', or the isotonic or spring scene)")
            self._output_adr, self._output_scale = int(self.model.sensor_adr[sensor]), 1e3   # m -> mm
        self._heater = self.agent_model.heater_mask
        self._hold_K = self.hold_temperature_C + ZERO_CELSIUS_K
        self._units = MarkovPlant(self.agent_model, self.n_units)
        self._tendon_columns = _as_slice(self.index.tendon_ids)
        self._actuator_columns = _as_slice(self.index.actuator_ids)
        self._anchor_sites, self._hook_sites = (
            [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, mjcf.unit_prefix(k, self.n_units) + end)
             for k in range(self.n_units)] for end in ("anchor", "hook"))
        self._pool = None
        # The shards take turns in their NumPy part: running it at the same time would only
        # trade the GIL back and forth, and taking turns staggers the shards so that one's
        # NumPy overlaps the other's MuJoCo step.
        self._numpy_turn = threading.Lock()

    # --- the Plant protocol -------------------------------------------------------

    def reset(self, seeds):
        n_runs = len(seeds)
        self._units.reset(seeds)
        params = self._draw_wires(seeds)
        self._noise_keys = ensemble.stream_keys(subsystem_seeds(seeds, SENSOR_NOISE), 2)
        n_shards = max(1, min(self.n_threads, n_runs // MIN_RUNS_PER_THREAD))
        batch_threads = self.n_threads if n_shards == 1 else 1    # one shard: MuJoCo's own threads
        self._shards = [self._new_shard(_take_runs(params, block), batch_threads)
                        for block in np.array_split(np.arange(n_runs), n_shards)]
        self.time_s = 0.0
        self._period = 0
        self._history = [self._read_output()] * (self.sensor_latency_periods + 1)

    def advance(self, broadcast_params):
        self._units.advance(broadcast_params)
        heater_on = self._heater[self._units.unit_states()]
        busy = [(s, r) for s, r in zip(self._shards, self._first_rows()) if s.active.size]
        calls = [lambda s=s, r=r: self._step_shard(s, heater_on[r:r + s.active.size], r) for s, r in busy]
        if len(calls) > 1 and min(s.active.size for s, _ in busy) >= MIN_RUNS_THREADED:
            self._in_parallel(calls)
        else:           # too few runs left to be worth a thread hand-off every step
            for call in calls:
                call()
        self.time_s += self.control_period_s
        self._period += 1
        self._check_health()
        self._history = self._history[1:] + [self._read_output()]

    def measure(self):
        y = self._history[0]
        if self.sensor_noise_sd_N > 0:
            u = ensemble.uniforms(self._noise_keys, self._period)
            y = y + self.sensor_noise_sd_N * np.sqrt(-2 * np.log1p(-u[:, 0])) * np.cos(2 * np.pi * u[:, 1])
        return y

    def counts(self):
        return self._units.counts()

    def unit_states(self):
        return self._units.unit_states()

    def keep(self, runs):
        n_active = sum(s.active.size for s in self._shards)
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
        self._units.keep(runs)
        for shard, first in zip(self._shards, self._first_rows()):
            shard.keep(runs[(runs >= first) & (runs < first + shard.active.size)] - first)
        self._noise_keys = self._noise_keys[runs]
        self._history = [h[runs] for h in self._history]

    # --- what observers may read --------------------------------------------------

    @property
    def sma_state(self) -> sma.SMAState:
        """SMA state of every active run's wires, ``(n_runs, n_units)`` per field."""
        return sma.SMAState(*(np.concatenate([getattr(s.sma_state, f) for s in self._shards])
                              for f in ("temperature_K", "martensite_fraction", "band_progress")))

    @property
    def tension_N(self) -> np.ndarray:
        """Wire tensions ``(n_runs, n_units)`` (N), as sent to the actuators."""
        return np.concatenate([s.tension_N for s in self._shards])

    def period_data(self, name: str) -> np.ndarray:
        """MjData field ``name`` of every active run at the end of the last control period,
        ``(n_runs, ...)``; one of :data:`PERIOD_FIELDS`."""
        return np.concatenate([s.period_data[name] for s in self._shards])

    def unit_signals(self) -> dict:
        """Per-unit physics ``(n_runs, n_units)``: temperature, martensite fraction, tension."""
        state = self.sma_state
        return {"temperature_C": state.temperature_K - ZERO_CELSIUS_K,
                "martensite_fraction": state.martensite_fraction,
                "tension_N": self.tension_N}

    def bundle_geometry(self) -> dict:
        """Wire end points ``(n_runs, n_units, 3)`` (m) and the hook pose (``(n_runs, 3)``, wxyz)."""
        xpos = self.period_data("site_xpos")
        hook = self.index.hook_body_id
        return {"wire_start": xpos[:, self._anchor_sites], "wire_end": xpos[:, self._hook_sites],
                "hook_position": self.period_data("xpos")[:, hook], "hook_quat": self.period_data("xquat")[:, hook]}

    def bundle_static(self) -> dict:
        """Geometry that never moves: the anchor plate, the hook's box, wire radius, colour range."""
        m = self.model
        plate, hook = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("plate_geom", "hook_geom"))
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        return {"anchor_position": data.geom_xpos[plate].copy(), "anchor_box_half_size": m.geom_size[plate].copy(),
                "hook_box_half_size": m.geom_size[hook].copy(), "wire_radius_m": float(np.mean(self.wire.diameter_m)) / 2,
                "temperature_range_C": (self.wire.ambient_temperature_K - ZERO_CELSIUS_K, self.hold_temperature_C)}

    # --- internals ----------------------------------------------------------------

    @property
    def output_unit(self) -> str:
        """Unit of :meth:`measure`: ``"N"`` (force) or ``"mm"`` (position)."""
        return OUTPUTS[self.output]

    def _read_output(self) -> np.ndarray:
        """The selected output now (load cell in N, or load slide in mm), active runs only."""
        return self.period_data("sensordata")[:, self._output_adr] * self._output_scale

    def _draw_wires(self, seeds) -> WireParams:
        v = self.variability
        per_run = [self.wire.with_variability(np.random.default_rng(s), (self.n_units,),
                                              diameter_cv=v.diameter_cv, length_cv=v.length_cv,
                                              temperature_sd_K=v.temperature_sd_K)
                   for s in subsystem_seeds(seeds, VARIABILITY)]
        return self.wire.replace(**{f: np.stack([getattr(p, f) for p in per_run]) for f in PER_UNIT_FIELDS})

    def _new_shard(self, params: WireParams, threads: int) -> "_Shard":
        """A Batch of these runs on ``threads`` threads, relaxed at ambient, outputs consistent."""
        n_runs = len(params.length_m)
        batch = mujoco.batch.Batch(self.model, n_runs, threads, persistent=True)
        fields = {name: batch.bind(name) for name in STEP_FIELDS}   # before the first call, or outputs read 0
        batch.reset()
        state = sma.initial_state(params, (n_runs, self.n_units))
        strain = params.pre_strain + (self.index.rest_length_m - params.length_m) / params.length_m
        tension = sma.tension_N(params, strain, state.temperature_K, state.martensite_fraction)
        fields["ctrl"][:, self._actuator_columns] = tension
        batch.forward()
        shard = _Shard(batch, fields, params, state, tension, np.arange(n_runs))
        shard.read_period_data()
        return shard

    def _step_shard(self, shard: "_Shard", heater_on: np.ndarray, first_row: int) -> None:
        """The ``n_sub`` physics steps of one shard (called in a worker thread)."""
        everyone = shard.active.size == shard.batch.nsim
        rows, ids = (slice(None), None) if everyone else (shard.active, shard.active)
        length, ctrl = shard.fields["ten_length"], shard.fields["ctrl"]
        tendons, actuators = self._tendon_columns, self._actuator_columns
        # strain = pre_strain + (L − ℓ_i) / ℓ_i = L / ℓ_i + offset, ℓ_i each unit's wire length
        inv_length = 1.0 / np.broadcast_to(shard.params.length_m, heater_on.shape)
        offset = shard.params.pre_strain - 1.0
        # the driver's resistance feedback: full current up to HOLD_BAND_K below the hold
        # temperature, then proportionally less, so a held wire settles smoothly (a
        # bang-bang hold would jitter and ratchet the hysteresis with every reversal)
        gain = self.heater_current_A / HOLD_BAND_K * heater_on
        current, strain = np.empty(heater_on.shape), np.empty(heater_on.shape)

        def heater_current(temperature_K):
            np.subtract(self._hold_K, temperature_K, out=current)
            np.clip(current, 0.0, HOLD_BAND_K, out=current)
            np.multiply(current, gain, out=current)

        heater_current(shard.sma_state.temperature_K)
        wires_move = self.model.nv > 0          # with no degree of freedom, lengths never change
        for k in range(self.n_sub):
            with self._numpy_turn:              # one shard's NumPy at a time, the other steps MuJoCo
                if wires_move or k == 0:
                    np.multiply(length[rows, tendons], inv_length, out=strain)
                    strain += offset
                shard.sma_state, shard.tension_N = sma.step(shard.params, shard.sma_state, current,
                                                            strain, self.physics_step_s)
                heater_current(shard.sma_state.temperature_K)   # the next step's, while T is in cache
                ctrl[rows, actuators] = shard.tension_N
            try:
                shard.batch.step(ids=ids, stage=mujoco.mjtStage.mjSTAGE_VEL)
            except mujoco.batch.SimulationError as failure:
                run = first_row + int(np.flatnonzero(shard.active == failure.ids[0])[0])
                raise RuntimeError(f"MuJoCo failed near t = {self.time_s + k * self.physics_step_s:.3f} s "
                                   f"in run position {run}: {shard.batch.error(int(failure.ids[0]))}") from None
        shard.read_period_data()

    def _in_parallel(self, calls) -> None:
        """Run ``calls`` on the shard threads; all finish before the first failure is raised."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.n_threads, thread_name_prefix="smamuscle-shard")
        futures = [self._pool.submit(call) for call in calls]
        wait(futures)
        for future in futures:
            future.result()

    def _first_rows(self) -> list[int]:
        """Row of every shard's first active run in the plant's (n_runs, ...) arrays."""
        return [0] + list(np.cumsum([s.active.size for s in self._shards])[:-1])

    def _check_health(self):
        for shard, first in zip(self._shards, self._first_rows()):
            counts = shard.batch.warning[shard.active, :, 1]          # [lastinfo, number] per warning
            warned = np.flatnonzero((counts > 0).any(axis=-1))
            if warned.size:
                run, kind = warned[0], int(np.flatnonzero(counts[warned[0]])[0])
                where = ""
                if kind == mujoco.mjtWarning.mjWARN_BADCTRL:   # lastinfo is the actuator
                    actuator = int(shard.batch.warning[shard.active[run], kind, 0])
                    where = f", unit {int(np.flatnonzero(self.index.actuator_ids == actuator)[0])}"
                raise RuntimeError(f"MuJoCo warning {mujoco.mjtWarning(kind).name} by t = {self.time_s:.3f} s "
                                   f"in run position {first + run}{where}")
        bad = ~(np.isfinite(self.tension_N) & np.isfinite(self.sma_state.temperature_K))
        if bad.any():
            run, unit = np.argwhere(bad)[0]
            raise RuntimeError(f"non-finite SMA state at t = {self.time_s:.3f} s in run position {run}, "
                               f"unit {unit}")


#: a batch is split into shards of at least this many runs (fewer share one Batch on
#: MuJoCo's own threads, which is faster for them)
MIN_RUNS_PER_THREAD = 64
#: shards that retirement left with fewer runs than this are stepped one after another:
#: a thread hand-off every physics step costs more than it saves (measured: at 8 runs a
#: shard 0.87 s threaded vs 0.60 s in turn; at 16, 0.78 vs 0.92; at 32, 1.0 vs 1.6)
MIN_RUNS_THREADED = 16
#: MjData fields bound to every shard's Batch, used in every physics step
STEP_FIELDS = ("ctrl", "ten_length")
#: MjData fields read once per control period (the output, and what observers draw); a
#: bound output is copied out after every step, which would cost ~8 % of the stepping
PERIOD_FIELDS = ("qpos", "sensordata", "site_xpos", "xpos", "xquat")


@dataclass
class _Shard:
    """A contiguous block of runs: its Batch, bound fields, wires and SMA state.

    ``active`` lists the batch's simulations still running (retired runs stay in the
    Batch and are no longer stepped); ``params``, ``sma_state``, ``tension_N`` and
    ``period_data`` hold active rows only, the bound ``fields`` every simulation.
    """

    batch: mujoco.batch.Batch
    fields: dict
    params: WireParams
    sma_state: sma.SMAState
    tension_N: np.ndarray
    active: np.ndarray
    period_data: dict = field(default_factory=dict)
    _data: mujoco.MjData | None = None

    def read_period_data(self) -> None:
        """Copy :data:`PERIOD_FIELDS` of the active simulations out of the Batch."""
        if self._data is None:
            self._data = mujoco.MjData(self.batch.model)
        data = self._data
        self.period_data = {name: np.empty((self.active.size,) + getattr(data, name).shape)
                            for name in PERIOD_FIELDS}
        for row, sim in enumerate(self.active):
            self.batch.get_data(int(sim), data)
            for name, values in self.period_data.items():
                values[row] = getattr(data, name)

    def keep(self, rows: np.ndarray) -> None:
        self.active = self.active[rows]
        self.period_data = {name: values[rows] for name, values in self.period_data.items()}
        self.params = _take_runs(self.params, rows)
        self.sma_state = sma.SMAState(*(a[rows] for a in (
            self.sma_state.temperature_K, self.sma_state.martensite_fraction, self.sma_state.band_progress)))
        self.tension_N = self.tension_N[rows]


def _take_runs(params: WireParams, rows) -> WireParams:
    """The wires of some runs (rows of the per-unit fields)."""
    return params.replace(**{f: np.asarray(getattr(params, f))[rows]
                             for f in PER_UNIT_FIELDS if np.ndim(getattr(params, f))})


def _as_slice(ids: np.ndarray) -> slice:
    """Contiguous ascending ids as a slice (a view instead of a fancy-index copy)."""
    if not np.array_equal(ids, np.arange(ids[0], ids[0] + ids.size)):
        raise ValueError("the muscle's tendons and actuators must be numbered contiguously")
    return slice(int(ids[0]), int(ids[0]) + ids.size)
