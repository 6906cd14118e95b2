"""Rerun recordings of the closed loop: the :class:`Recorder` observer.

The visualisation package (this module, :mod:`smamuscle.viz.streams`, which opens
streams, viewers and the run/campaign entry points, and :mod:`smamuscle.viz.figures`)
is the only one that imports ``rerun`` or matplotlib.

:class:`Recorder` is an observer of :func:`smamuscle.simulate.closed_loop`, like
``TraceRecorder``: it reads each :class:`~smamuscle.simulate.Step` and never changes
the loop. It buffers one run's rows and sends them with ``send_columns`` every
``flush_every`` steps (one ``log`` per unit per step would cost more than the physics).
Timelines: ``step`` (sequence) and, for a plant with a control period, ``sim_time``
(duration t × control period); the wall-clock ``log_time``/``log_tick`` timelines are
off, so files are reproducible. Per-unit physics and the bundle are recorded for plants
that are :class:`~smamuscle.plant.PhysicalPlant`.

Entity paths (under an optional prefix such as ``examples/run_0``)::

    force/{measured,reference,estimate,predicted,true}   y, y_ref, H[0]·N̂, c·A(u)·N̂, true y
    filter/{nis,dead_fraction}                       Kalman NIS; estimated dead fraction (if estimated)
    counts/{true,estimated}                          BarChart per step
    state/true/<plant state>, state/estimated/<model state>  ([N̂, N̂−2σ, N̂+2σ]); with
                                                     several bundles <bundle>/<state>
    outputs/<sensor>                                 plant.outputs() (SensedPlant: every
                                                     load cell, the lift or the joint angle)
    broadcast/<parameter>
    units/{temperature_C,martensite_fraction,tension_N}      plant.unit_signals()
    units/power_W                                    the same, if the plant offers it (physics)
    units/fsm/unit_<i>                               StateChange, plant.unit_states()
    bundle/{anchor,hook,wires}                       plant.bundle_static()/bundle_geometry()
    bundle/hook/pulley                               the joint's pulley, turning with its link
    log                                              TextLog (INFO summary, ERROR on failure)

``c`` is the policy's output row (H[0] one-step, H*[0] K-step, eq 26-28): the loop's own
prediction (``Step.prediction``), logged at the step whose broadcast it judges.
"""
from __future__ import annotations

import functools
import json
import traceback

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from ..plant import PhysicalPlant, SensedPlant
from ..simulate import versions

APP_ID = "smamuscle"
SIGNALS = ("temperature_C", "martensite_fraction", "tension_N")    # every PhysicalPlant's
#: per-unit signals recorded when the plant offers them (the physics plant's Joule power)
OPTIONAL_SIGNALS = ("power_W",)
GEOMETRY = ("wire_start", "wire_end", "hook_position", "hook_quat")
PALETTE = (0x1F77B4, 0xFF7F0E, 0x2CA02C, 0xD62728, 0x9467BD, 0x8C564B, 0xE377C2,
           0x7F7F7F, 0xBCBD22, 0x17BECF)
PANELS = (rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
           rrb.TimePanel(timeline="step", state="collapsed"))


def _rgba(i: int, alpha: int = 255) -> int:
    return (PALETTE[i % len(PALETTE)] << 8) | alpha


def _state_colors(heater_mask) -> np.ndarray:
    """Heated states in shades of red, the others in shades of blue (RGBA uint32)."""
    hot, cold = np.cumsum(heater_mask) - 1, np.cumsum(~np.asarray(heater_mask)) - 1
    red = [0xF4A582FF, 0xD6604DFF, 0xB2182BFF, 0x67001FFF]
    blue = [0x2166ACFF, 0x4393C3FF, 0x92C5DEFF, 0xD1E5F0FF]
    return np.array([red[h % 4] if on else blue[c % 4]
                     for on, h, c in zip(heater_mask, hot, cold)], dtype=np.uint32)


class Recorder:
    """Closed-loop observer that records run position ``run_position`` to ``stream``.

    Parameters
    ----------
    stream : rr.RecordingStream
        Explicit stream (no global), e.g. ``Stream(...).rec``.
    scenario, seed
        For the recording properties (the scenario's effective parameters).
    run_position : int
        Position of the recorded run in the simulated batch (``Step.active`` values).
    run_index : int, optional
        The run's campaign index, for the properties (default ``run_position``).
    prefix : str
        Entity-path prefix, e.g. ``"examples/run_0"``.
    properties, blueprint : bool
        Send recording properties now / the default blueprint at the first step.

    Rows are buffered: call :meth:`finish` (or :meth:`fail`) after the loop, before
    closing the stream; :func:`~smamuscle.viz.streams.record_run` does this for you.
    """

    def __init__(self, stream, scenario, seed: int, run_position: int = 0, *,
                 run_index: int | None = None, prefix: str = "", flush_every: int = 500,
                 properties: bool = True, blueprint: bool = True):
        self.stream, self.scenario, self.seed = stream, scenario, int(seed)
        self.position = int(run_position)
        self.run_index = self.position if run_index is None else int(run_index)
        self.prefix = prefix.strip("/")
        self.flush_every = int(flush_every)
        self.last_step = -1
        self.started = False  # set at the first step, once the plant's names are known
        self.period_s = None
        self._want_blueprint, self._last_states = blueprint, None
        self._rows: list[dict] = []
        if properties:
            send_properties(stream, scenario, seed, [self.run_index])

    def path(self, *parts: str) -> str:
        return "/".join(p for p in (self.prefix, *parts) if p)

    def __call__(self, step) -> None:
        active, i = step.active, self.position
        if not (i < len(active) and active[i] == i):  # runs were retired: search
            hit = np.flatnonzero(active == self.position)
            if hit.size == 0:
                return
            i = int(hit[0])
        if not self.started:
            self._start(step)
        estimate = step.estimate
        row = {"t": step.t, "y": float(step.y[i]), "y_true": float(step.y_true[i]), "y_ref": float(step.y_ref),
               "counts": step.counts[i].copy(), "estimate": estimate.counts[i].copy(),
               "estimated_output": float(step.estimated_output[i]), "prediction": float(step.prediction[i]),
               "broadcast": step.broadcast[i].copy()}
        if estimate.covariance is not None:
            row["variance"] = np.diagonal(estimate.covariance[i]).copy()
        if estimate.nis is not None:
            row["nis"] = float(estimate.nis[i])
        if step.dead_fraction_estimate is not None:
            row["dead_fraction"] = float(step.dead_fraction_estimate[i])
        if self._has_states:
            states = step.plant.unit_states()
            if states is not None:
                row["states"] = states[i].copy()
        if self._sensed:
            row["outputs"] = np.array([values[i] for values in step.plant.outputs().values()], dtype=float)
        if self._physical:
            signals, geometry = step.plant.unit_signals(), step.plant.bundle_geometry()
            row.update({k: np.array(signals[k][i], dtype=float) for k in self._signals})
            row.update({k: np.array(geometry[k][i], dtype=float) for k in GEOMETRY})
        self._rows.append(row)
        self.last_step = step.t
        if len(self._rows) >= self.flush_every:
            self.flush()

    def _start(self, step) -> None:
        """Names, static styles and the blueprint, once the plant is known."""
        self.started = True
        plant = step.plant
        units = plant.agent_model
        self.plant_states, self.parameters = list(units.state_names), list(units.parameter_names)
        self.model_states = list(step.model.state_names)
        self.period_s, unit = plant.control_period_s, plant.output_unit
        self._heater = np.asarray(units.heater_mask)
        self._has_states = plant.unit_states() is not None
        self._physical = isinstance(plant, PhysicalPlant)
        self._sensed = isinstance(plant, SensedPlant)
        self.sensors = list(plant.outputs()) if self._sensed else []
        bundles = list(plant.bundle_names) if self._sensed else []
        self.plant_state_paths = _per_bundle(self.plant_states, step.counts.shape[-1], bundles)
        self.model_state_paths = _per_bundle(self.model_states, step.estimate.counts.shape[-1], bundles)
        self.parameter_paths = _per_bundle(self.parameters, step.broadcast.shape[-1], bundles)
        offered = plant.unit_signals() if self._physical else {}
        self._signals = SIGNALS + tuple(k for k in OPTIONAL_SIGNALS if k in offered)
        self._filtered = step.estimate.nis is not None
        states = plant.unit_states()                     # every bundle's units, side by side
        self.n_units = int(plant.n_units if states is None else states.shape[1])
        self._digits = len(str(max(self.n_units - 1, 1)))
        self.stream.send_property("plant", _property_values(
            {"output_unit": unit, "control_period_s": self.period_s, "plant_states": self.plant_states,
             "model_states": self.model_states, "n_units": self.n_units}))
        log = self.stream.log
        for k, (name, label) in enumerate((("measured", "measured y"), ("reference", "y_ref"),
                                           ("estimate", "H·N̂"), ("predicted", "c·A(u)·N̂"), ("true", "true y"))):
            log(self.path("force", name), rr.SeriesLines(names=[f"{label} ({unit})"], colors=[_rgba(k)]),
                static=True)
        for k, name in enumerate(self.parameter_paths):
            log(self.path("broadcast", name), rr.SeriesLines(names=[name], colors=[_rgba(k)]), static=True)
        for k, name in enumerate(self.model_state_paths):
            log(self.path("state", "estimated", name), rr.SeriesLines(
                names=[f"{name} estimate", "−2σ", "+2σ"], widths=[2.0, 1.0, 1.0],
                colors=np.array([_rgba(k), _rgba(k, 90), _rgba(k, 90)], dtype=np.uint32)), static=True)
        for name in self.sensors:
            log(self.path("outputs", name), rr.SeriesLines(names=[name]), static=True)
        for name in self.plant_state_paths:
            log(self.path("state", "true", name),
                rr.SeriesLines(names=[f"{name} true"], colors=[0x333333FF]), static=True)
        for name, k in (("true", 7), ("estimated", 0)):
            log(self.path("counts", name), [rr.components.ColorBatch(_rgba(k)).described(
                rr.BarChart.descriptor_color())], static=True)
        if self._physical:
            names = [f"unit {u}" for u in range(self.n_units)]
            for key in self._signals:
                log(self.path("units", key), rr.SeriesLines(names=names), static=True)
        if self._has_states:
            config = list(rr.StateConfiguration(  # serialised once, logged per unit
                values=self.plant_states, labels=self.plant_states,
                colors=_state_colors(self._heater)).as_component_batches())
            for u in range(self.n_units):
                log(self._unit_path(u), config, static=True)
        if self._physical:
            self._log_bundle_static(plant)
        if self._want_blueprint:
            self.stream.send_blueprint(self.blueprint(), make_active=False, make_default=True)

    def _unit_path(self, u: int) -> str:
        return self.path("units", "fsm", f"unit_{u:0{self._digits}d}")

    def _log_bundle_static(self, plant: PhysicalPlant) -> None:
        static = plant.bundle_static()
        self._temperature_range = tuple(static["temperature_range_C"])
        self._anchor = np.asarray(static["anchor_position"], dtype=float) if "anchor_position" in static else None
        log = self.stream.log
        log(self.path("bundle"), rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)  # MuJoCo z up
        log(self.path("bundle", "wires"), rr.LineStrips3D.from_fields(radii=[float(static["wire_radius_m"])]),
            static=True)
        if "anchor_position" in static:                 # a user's model has its wires drawn only
            log(self.path("bundle", "anchor"), rr.Boxes3D(centers=[static["anchor_position"]],
                                                          half_sizes=[static["anchor_box_half_size"]],
                                                          colors=[0x888888FF]), static=True)
            log(self.path("bundle", "hook"), rr.Boxes3D(centers=[static.get("hook_box_center", np.zeros(3))],
                                                        half_sizes=[static["hook_box_half_size"]],
                                                        colors=[0xBBBB44FF]), static=True)
        if "pulley_radius_m" in static:                 # a cylinder along the link frame's y, the hinge axis
            log(self.path("bundle", "hook", "pulley"), rr.Cylinders3D(
                lengths=[2 * static["pulley_half_length_m"]], radii=[static["pulley_radius_m"]],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=[1.0, 0.0, 0.0], degrees=90.0)],
                colors=[0xC09A4CFF]), static=True)

    def flush(self) -> None:
        """Send the buffered rows (one ``send_columns`` per entity)."""
        rows, self._rows = self._rows, []
        if not rows:
            return
        t = np.array([r["t"] for r in rows])
        index = self._index(t)
        stack = {k: np.stack([r[k] for r in rows]) for k in rows[0] if k != "t"}
        est, u = stack["estimate"], stack["broadcast"]
        for name, values in (("measured", stack["y"]), ("reference", stack["y_ref"]),
                             ("estimate", stack["estimated_output"]), ("predicted", stack["prediction"]),
                             ("true", stack["y_true"])):
            self._send(("force", name), index, rr.Scalars.columns(scalars=values))
        for k, name in enumerate(self.parameter_paths):
            self._send(("broadcast", name), index, rr.Scalars.columns(scalars=u[:, k]))
        for k, name in enumerate(self.plant_state_paths):
            self._send(("state", "true", name), index, rr.Scalars.columns(scalars=stack["counts"][:, k]))
        for k, name in enumerate(self.sensors):
            self._send(("outputs", name), index, rr.Scalars.columns(scalars=stack["outputs"][:, k]))
        sigma = 2.0 * np.sqrt(np.maximum(stack["variance"], 0.0)) if "variance" in stack else None
        for k, name in enumerate(self.model_state_paths):
            values = est[:, k] if sigma is None else np.column_stack(
                [est[:, k], est[:, k] - sigma[:, k], est[:, k] + sigma[:, k]])
            self._send(("state", "estimated", name), index, rr.Scalars.columns(scalars=values))
        for name, values in (("true", stack["counts"]), ("estimated", est)):
            self._send(("counts", name), index, [_bar_column(values)])
        for key in ("nis", "dead_fraction"):
            if key in stack:
                self._send(("filter", key), index, rr.Scalars.columns(scalars=stack[key]))
        for key in self._signals:
            if key in stack:
                self._send(("units", key), index, rr.Scalars.columns(scalars=stack[key]))
        if "states" in stack:
            self._send_state_changes(t, stack["states"])
        if "wire_start" in stack:
            self._send_bundle(index, stack)

    def _send(self, parts, index, columns) -> None:
        self.stream.send_columns(self.path(*parts), indexes=index, columns=columns)

    def _index(self, t: np.ndarray):
        index = [rr.TimeColumn("step", sequence=t)]
        if self.period_s is not None:
            index.append(rr.TimeColumn("sim_time", duration=self._sim_time(t)))
        return index

    def _sim_time(self, t):
        """t control periods as whole nanoseconds (so 3 × 1.2 s is 3.6 s, not 3.599999999)."""
        return np.rint(np.asarray(t) * self.period_s * 1e9).astype(np.int64).astype("timedelta64[ns]")

    def _send_state_changes(self, t: np.ndarray, states: np.ndarray) -> None:
        previous = np.full(states.shape[1], -1) if self._last_states is None else self._last_states
        changed = states != np.vstack([previous[None], states[:-1]])
        names, descriptor = pa.array(self.plant_states), rr.StateChange.descriptor_state()
        for u in np.flatnonzero(changed.any(axis=0)):
            rows = np.flatnonzero(changed[:, u])
            column = rr.ComponentColumn(descriptor, _Arrow(names.take(states[rows, u]), descriptor))
            self.stream.send_columns(self._unit_path(int(u)), indexes=self._index(t[rows]),
                                     columns=[column])
        self._last_states = states[-1].copy()

    def _send_bundle(self, index, stack) -> None:
        n, n_wires = stack["wire_start"].shape[:2]
        strips = np.stack([stack["wire_start"], stack["wire_end"]], axis=-2).reshape(-1, 2, 3)
        if "temperature_C" in stack:
            low, high = self._temperature_range
            heat = np.clip((stack["temperature_C"] - low) / (high - low), 0.0, 1.0)
        elif "states" in stack:
            heat = self._heater[stack["states"]].astype(float)
        else:
            heat = np.zeros((n, n_wires))
        cold, hot = np.array([31, 119, 180]), np.array([214, 39, 40])
        rgb = (cold + heat.reshape(-1, 1) * (hot - cold)).astype(np.uint8)
        colors = np.column_stack([rgb, np.full(len(rgb), 255, np.uint8)])
        self._send(("bundle", "wires"), index,
                   rr.LineStrips3D.columns(strips=strips, colors=colors).partition([n_wires] * n))
        quat_xyzw = stack["hook_quat"][:, [1, 2, 3, 0]]  # MuJoCo wxyz -> Rerun xyzw
        self._send(("bundle", "hook"), index, rr.Transform3D.columns(
            translation=stack["hook_position"], quaternion=quat_xyzw))

    def log_text(self, text: str, level=rr.TextLogLevel.INFO, t: int | None = None) -> None:
        """A TextLog entry at step ``t`` (default: the step after the last recorded one)."""
        t = self.last_step + 1 if t is None else t
        self.stream.set_time("step", sequence=t)
        if self.period_s is not None:
            self.stream.set_time("sim_time", duration=self._sim_time(t))
        self.stream.log(self.path("log"), rr.TextLog(text, level=level))
        self.stream.reset_time()

    def finish(self, trace=None) -> str:
        """Send what is buffered and log (and return) a one-line summary of ``trace``."""
        self.flush()
        if trace is None:
            return ""
        text = f"{self.scenario.name} seed {self.seed} run {self.run_index}: {trace.n_steps} steps, {trace.summary()}"
        self.log_text(text, t=max(self.last_step, 0))
        return text

    def fail(self, error: BaseException) -> None:
        """Keep everything simulated so far and log ``error`` (level ERROR)."""
        try:
            self.flush()
        finally:
            text = "".join(traceback.format_exception(error)).rstrip()
            self.log_text(f"simulation failed after step {self.last_step}: {text}",
                          level=rr.TextLogLevel.ERROR)

    def blueprint(self) -> rrb.Blueprint:
        return rrb.Blueprint(self.layout(), *PANELS)

    def layout(self):
        """The default layout of one run (a container, reusable inside other blueprints)."""
        p = self.path
        closed_loop = rrb.Vertical(
            rrb.TimeSeriesView(origin=p("force"), name="force"),
            rrb.Horizontal(rrb.BarChartView(origin=p("counts", "true"), name="true counts"),
                           rrb.BarChartView(origin=p("counts", "estimated"), name="estimated counts")),
            rrb.TimeSeriesView(origin=p("broadcast"), name="broadcast"),
            rrb.TextLogView(origin=p("log"), name="log"),
            row_shares=[3, 2, 2, 1], name="closed loop")
        estimates = rrb.Grid(*[rrb.TimeSeriesView(
            origin=p("state"), contents=[f"$origin/estimated/{s}", f"$origin/true/{s}"], name=s)
            for s in self.model_state_paths], name="estimates ±2σ")
        tabs = [estimates]
        if self._filtered:
            tabs.append(rrb.TimeSeriesView(origin=p("filter"), name="filter (NIS, dead fraction)"))
        if self._has_states:
            tabs.append(rrb.StateTimelineView(origin=p("units", "fsm"), name="unit states"))
        limb = self._physical and len(self.model_state_paths) > len(self.model_states)   # several bundles: a joint
        if self._physical:
            tabs.append(rrb.Vertical(*[rrb.TimeSeriesView(origin=p("units", k), name=k)
                                       for k in self._signals], name="unit signals"))
            eye = None
            if limb and self._anchor is not None:        # the joint from its side, as models/scene_joint.xml's camera
                eye = rrb.EyeControls3D(position=self._anchor + np.array([0.04, -0.17, 0.03]),
                                        look_target=self._anchor + np.array([0.04, 0.0, 0.0]), eye_up=(0.0, 0.0, 1.0))
            tabs.append(rrb.Spatial3DView(origin=p("bundle"), name="bundle", eye_controls=eye))
        if self._sensed:
            tabs.append(rrb.TimeSeriesView(origin=p("outputs"), name="sensors"))
        return rrb.Horizontal(closed_loop, rrb.Tabs(*tabs, active_tab="bundle" if limb else None),
                              column_shares=[1, 1], name=self.prefix or "run")


def _per_bundle(states: list[str], width: int, bundles: list[str]) -> list[str]:
    """The entity names of ``width`` count columns of ``states``: the states themselves, or
    ``<bundle>/<state>`` when the columns hold several bundles side by side."""
    if width == len(states):
        return list(states)
    blocks = width // len(states)
    names = bundles if len(bundles) == blocks else [f"bundle_{b}" for b in range(blocks)]
    return [f"{b}/{s}" for b in names for s in states]


def _bar_column(values: np.ndarray) -> rr.ComponentColumn:
    """One BarChart ``values`` tensor per row, built as a single Arrow array.

    ``TensorDataBatch`` refuses batches and one ``log`` per step costs ~0.5 ms, so the
    rows are assembled directly in Rerun's TensorData layout and checked against it.
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    n, m = values.shape
    reference = rr.components.TensorDataBatch(values[0]).as_arrow_array()
    shape_type, names_type, buffer_type = (field.type for field in reference.type)
    offsets = np.arange(n + 1, dtype=np.int32)
    children = [pa.ListArray.from_arrays(pa.array(offsets * m), pa.array(values.ravel()), type=f.type)
                if f.name == "F64" else pa.array([], type=f.type) for f in buffer_type]
    code = buffer_type.type_codes[[f.name for f in buffer_type].index("F64")]
    buffer = pa.Array.from_buffers(buffer_type, n, [None, pa.py_buffer(np.full(n, code, np.int8)),
                                                    pa.py_buffer(offsets[:-1].copy())], children=children)
    shape = pa.ListArray.from_arrays(pa.array(offsets), pa.array(np.full(n, m, np.uint64)), type=shape_type)
    array = pa.StructArray.from_arrays([shape, pa.nulls(n, names_type), buffer], fields=list(reference.type))
    if not array.slice(0, 1).equals(reference):
        raise RuntimeError("Rerun's TensorData layout changed; update smamuscle.viz.recorder._bar_column")
    descriptor = rr.BarChart.descriptor_values()
    return rr.ComponentColumn(descriptor, _Arrow(array, descriptor))


class _Arrow:
    """A ready Arrow array as a ``ComponentBatchLike`` (what ``ComponentColumn`` wraps)."""

    def __init__(self, array: pa.Array, descriptor):
        self.as_arrow_array = lambda: array
        self.component_descriptor = lambda: descriptor


def _property_values(mapping: dict) -> rr.AnyValues:
    """Scalars and strings as they are, anything else as JSON text; None is left out (a
    property keeps one type per name)."""
    def plain(v):
        return v if isinstance(v, (bool, int, float, str)) else json.dumps(v, default=str)
    return rr.AnyValues(**{str(k): plain(v) for k, v in mapping.items() if v is not None})


def send_properties(stream, scenario, seed: int, runs, **extra) -> None:
    """Recording name and the ``scenario``, ``parameters`` and ``versions`` properties. The
    seed is its decimal text: seeds go to 2^128 − 1, a property integer only to 2^63 − 1
    (and a property keeps one type per name in a process)."""
    runs = [int(k) for k in runs]
    stream.send_recording_name(f"{scenario.name} seed {seed} runs {runs}")
    stream.send_property("scenario", _property_values(
        {"name": scenario.name, "description": scenario.description, "seed": str(int(seed)), "runs": runs,
         **extra}))
    stream.send_property("parameters", _property_values(scenario.parameters.as_dict()))
    stream.send_property("versions", _property_values(_versions()))


@functools.cache
def _versions() -> dict:
    """Package versions (reading package metadata costs ~10 ms; they do not change)."""
    return {k: str(v) for k, v in versions().items()}
