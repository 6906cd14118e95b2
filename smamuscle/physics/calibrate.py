"""Identify the augmented agent model (Fig. 4, eq 24) from the SMA physics.

Every unit of a physics plant is commanded to contract (p_RC = 1) and held for
``hold_periods`` control periods, then to relax (p_CR = 1) and held again. At the end
of each period one of two signals is sampled (``source``):

- ``"tensions"``, the per-unit wire tensions: used for the load-cell force of the
  isometric scene (the default there), where the load cell reads exactly their sum,
  so the bundle output is additive over units and the per-unit spread is observable;
- ``"output"``, the plant's measured output itself (:meth:`PhysicsPlant.measure`, the
  force or the load position, see ``Rig.output``): used for every other
  scene/output. In the isotonic and spring rigs the wires share one moving load, so a
  unit's tension depends on all the others and their sum is not a per-unit quantity;
  the row is then identified in the units of what the controller actually measures.

From the sampled signal:

- unit output y_c: the output of one fully contracted unit (mean contracted tension,
  or the bundle's contracted output / N); relaxed output y_R likewise;
- heating delay d_h: the periods before the mean signal is within ``tolerance`` of
  the contract/relax swing |y_c − y_R| of its contracted value, minus one (the paper's
  C1..C_dh are the periods still rising); cooling delay d_c likewise towards y_R;
  K = max(d_h, d_c) + 1 (eq 29). (The isometric cold force is ~7 % of F_c, well inside
  the margins of its curves, so the band is as good as ``tolerance`` · F_c there.)
- output row (in units of y_c, the "force row" of H): [y_R, h_1..h_dh, 1, c_1..c_dc],
  with h_k, c_k the mean signal k periods into heating or cooling, and its per-state
  variance, the r_j of eq 17: across units (``"tensions"``), or across runs of the
  bundle output divided by N (``"output"``: Var y = Σ_j N_j r_j with all N units in
  state j), in units of y_c².

A rig that gives no usable model raises :class:`~smamuscle.errors.CalibrationError`
naming the likely cause (the heater current, the hold temperature, the control period,
the ambient): heated wires that shed less than :data:`MIN_TRANSFORMED` of their
martensite, or cooled ones that regain less; an output that hardly changes
(:data:`MIN_SWING`) or whose contrast 1 − y_R / y_c is below :data:`MIN_CONTRAST`; a
curve that does not settle within the hold.

:meth:`Calibration.agent_model` scales the row back to the output's units (N or mm).
For a non-additive output (position; force against a spring) this linear row is
exact only at the all-relaxed and all-contracted ends; the closed loop corrects the
rest through the Kalman filter's measurement update.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import re
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .. import markov
from ..errors import CalibrationError
from ..files import cache_dir, write_json
from ..markov import PAPER_FORCE_ROW
from ..plant import run_seeds
from ..progress import ProgressBar
from . import mjcf, sma
from .plant import PhysicsPlant, Rig
from .wire import ZERO_CELSIUS_K

TOLERANCE = 0.05
#: the contract/relax swing below which an output counts as unchanged (relative); the
#: isotonic load cell, which reads the weight, changes by 4e-6 of it
MIN_SWING = 1e-3
#: the least contrast (y_c − y_R) / y_c of a usable output row, i.e. 1 − its relaxed entry.
#: Estimating counts divides output errors by it (a unit's stroke is κ y_c): at 0.25 they
#: grow fourfold, and the preload is three times the stroke. The shipped rigs give 0.94
#: (isometric), 1.00 (isotonic) and 0.48 (spring, half of it the spring's preload); a wire
#: that does not transform gives 0 or less (it only expands as it warms)
MIN_CONTRAST = 0.25
#: the least mean martensite fraction that heating must turn to austenite, and cooling
#: back, within the hold. Not "all of it": the spring rig's 70 °C hold stops at 37 %
#: martensite against its spring by design (the isometric and isotonic rigs reach 0 %);
#: 0.25 refuses the spring rig below a 63.8 °C hold, where its contrast reaches 0.26
MIN_TRANSFORMED = 0.25
#: a temperature within this of its target has arrived
SETTLED_K = 1.0
SOURCES = ("tensions", "output")
#: runs per calibration: per-unit tensions give n_units samples per run; the bundle
#: output gives one, so its run-to-run variance needs more runs
DEFAULT_RUNS = {"tensions": 2, "output": 8}
#: the bundle a rig is calibrated with: the model is per unit, and every rig scales its
#: load with N (models/README.md), so it holds for any n_units
CALIBRATION_UNITS = 50


#: outputs that do not grow with the number of wires: every rig scales its load with N
#: (models/README.md), so a force grows with N at the same fraction contracted, a lift does not
INTENSIVE_OUTPUTS = ("position",)


@dataclass(frozen=True)
class Calibration:
    scene: str
    control_period_s: float
    delay_states_heating: int
    delay_states_cooling: int
    K: int
    force_row: tuple[float, ...]
    force_row_variance: tuple[float, ...]
    unit_output: float
    tolerance: float
    heating_curve: tuple[float, ...]
    cooling_curve: tuple[float, ...]
    paper_force_row: tuple[float, ...] = PAPER_FORCE_ROW
    output: str = "force"
    output_unit: str = "N"
    source: str = "tensions"
    n_units: int = CALIBRATION_UNITS

    def for_units(self, n_units: int) -> Calibration:
        """The same rig with ``n_units`` wires. The row is per unit; a unit's share of an
        intensive output (:data:`INTENSIVE_OUTPUTS`, the lift) shrinks as 1/n_units, and the
        per-state variance, in units of the unit output, stays (so Var y ∝ 1/n_units)."""
        if self.output not in INTENSIVE_OUTPUTS or n_units == self.n_units:
            return self
        return dataclasses.replace(self, unit_output=self.unit_output * self.n_units / n_units, n_units=n_units)

    @property
    def unit_force_N(self) -> float:
        """The contracted unit's force in N (force outputs only; see ``unit_output``)."""
        if self.output != "force":
            raise ValueError(f"this calibration is of the {self.output!r} output "
                             f"({self.output_unit}); use unit_output")
        return self.unit_output

    def agent_model(self, in_output_units: bool = True) -> markov.AgentModel:
        """The identified refractory model; its output row in the output's units (N or mm),
        or in unit outputs."""
        scale = self.unit_output if in_output_units else 1.0
        return markov.refractory(self.delay_states_heating, self.delay_states_cooling,
                                 tuple(scale * f for f in self.force_row))

    def as_dict(self) -> dict:
        """The fields, plus ``unit_force_N`` for a force calibration (the CLI's JSON)."""
        fields = asdict(self)
        if self.output == "force":
            fields["unit_force_N"] = self.unit_output
        return fields

    @classmethod
    def from_dict(cls, fields) -> Calibration:
        """A calibration from its :meth:`as_dict`, validated field by field (ValueError names
        the first bad field)."""
        if not isinstance(fields, dict):
            raise ValueError(f"expected a JSON object, got {type(fields).__name__}")
        required = [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING]
        missing = [name for name in required if name not in fields]
        if missing:
            raise ValueError(f"field {missing[0]!r} is missing")
        names = {f.name for f in dataclasses.fields(cls)}
        values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items() if k in names}
        for name in ("delay_states_heating", "delay_states_cooling", "K"):
            if isinstance(values[name], bool) or not isinstance(values[name], int) or values[name] < 0:
                raise ValueError(f"field {name!r} must be an integer >= 0, got {values[name]!r}")
        for name in ("control_period_s", "unit_output", "tolerance"):
            if not _finite_number(values[name]) or not values[name] > 0:
                raise ValueError(f"field {name!r} must be a finite number > 0, got {values[name]!r}")
        n_states = values["delay_states_heating"] + values["delay_states_cooling"] + 2
        for name in ("force_row", "force_row_variance"):
            row = values[name]
            if not isinstance(row, tuple) or len(row) != n_states or not all(_finite_number(v) for v in row):
                raise ValueError(f"field {name!r} must hold {n_states} finite numbers (2 + the delay states), "
                                 f"got {fields[name]!r}")
        if min(values["force_row_variance"]) < 0:
            raise ValueError("field 'force_row_variance' must not be negative")
        n_units = values.get("n_units", CALIBRATION_UNITS)
        if isinstance(n_units, bool) or not isinstance(n_units, int) or n_units < 1:
            raise ValueError(f"field 'n_units' must be an integer >= 1, got {n_units!r}")
        for name in ("scene", "output", "output_unit", "source"):
            if name in values and not isinstance(values[name], str):
                raise ValueError(f"field {name!r} must be a string, got {values[name]!r}")
        for name in ("heating_curve", "cooling_curve", "paper_force_row"):
            if name in values and not (isinstance(values[name], tuple)
                                       and all(_finite_number(v) for v in values[name])):
                raise ValueError(f"field {name!r} must be a list of finite numbers")
        return cls(**values)


def _finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)


def _first_settled(curve: np.ndarray, final: float, band: float) -> int:
    """Index of the first period from which the curve stays within band of final."""
    outside = np.flatnonzero(np.abs(curve - final) > band)
    return 0 if outside.size == 0 else int(outside[-1]) + 1


def default_source(rig: Rig) -> str:
    """``"tensions"`` for the isometric load-cell force, else ``"output"`` (module doc)."""
    return "tensions" if (rig.scene == "isometric" and rig.output == "force") else "output"


def calibrate(rig: Rig, n_units: int = CALIBRATION_UNITS, hold_periods: int = 12, n_runs: int | None = None,
              seed: int = 0, tolerance: float = TOLERANCE, source: str | None = None) -> Calibration:
    """Drive an ``n_units`` bundle in ``rig`` (no sensor noise or latency) with contract/relax
    commands; see the module docstring.

    ``source`` (``"tensions"`` or ``"output"``) defaults to :func:`default_source`;
    ``n_runs`` to :data:`DEFAULT_RUNS` of the source. Raises :class:`CalibrationError`
    when the identified model is unusable (:func:`check_transformation`, :func:`check_contrast`).
    """
    source = default_source(rig) if source is None else source
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    n_runs = DEFAULT_RUNS[source] if n_runs is None else n_runs
    if source == "output" and n_runs < 2:
        raise ValueError("calibrating from the measured output needs n_runs >= 2 (its variance is across runs)")
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=n_units, rig=rig, n_threads=1)
    plant.reset(run_seeds(seed, range(n_runs)))
    sampled, means = [], [_wire_means(plant)]
    with ProgressBar(2 * hold_periods, "periods", description=f"calibrating the {rig.scene} rig") as bar:
        for command in ([1.0, 0.0], [0.0, 1.0]):
            for _ in range(hold_periods):
                plant.advance(np.tile(command, (n_runs, 1)))
                if source == "tensions":
                    sampled.append(plant.unit_signals()["tension_N"].ravel())
                else:
                    sampled.append(np.asarray(plant.measure(), dtype=float) / plant.n_units)
                means.append(_wire_means(plant))
                bar.set_done(len(sampled))
    wires = np.array(means)                             # (2 * hold + 1, 2): martensite, °C
    check_transformation(rig, wires, hold_periods)
    samples = np.array(sampled)                         # (2 * hold, n_runs * n_units) or (2 * hold, n_runs)
    per_sample = 1 if source == "tensions" else plant.n_units   # units behind one sample
    heating, cooling = samples[:hold_periods], samples[hold_periods:]
    unit_output, relaxed = heating[-1].mean(), cooling[-1].mean()
    check_contrast(rig, unit_output, relaxed, plant.n_units, wires)
    band = tolerance * (unit_output - relaxed)
    n_heat = _first_settled(heating.mean(axis=1), unit_output, band)
    n_cool = _first_settled(cooling.mean(axis=1), relaxed, band)
    if n_heat >= hold_periods - 1 or n_cool >= hold_periods - 1:
        _, _, hot, cold = _transformed(wires)
        cause = _heating_cause(rig, hot) if n_heat >= hold_periods - 1 else _cooling_cause(rig, cold)
        raise CalibrationError(f"the unit {rig.output} did not settle within the calibration hold "
                               f"(heating {n_heat}, cooling {n_cool} of {hold_periods} periods): likely {cause}")
    stages = [cooling[-1]] + list(heating[:n_heat]) + [heating[-1]] + list(cooling[:n_cool])
    row = [s.mean() / unit_output for s in stages]
    variance = [per_sample * s.var() / unit_output ** 2 for s in stages]
    return Calibration(
        scene=str(rig.scene), control_period_s=rig.control_period_s,
        delay_states_heating=n_heat, delay_states_cooling=n_cool,
        K=max(n_heat, n_cool) + 1,
        force_row=tuple(round(float(f), 6) for f in row),
        force_row_variance=tuple(float(v) for v in variance),
        unit_output=float(unit_output), tolerance=tolerance,
        heating_curve=tuple(float(f) for f in heating.mean(axis=1) / unit_output),
        cooling_curve=tuple(float(f) for f in cooling.mean(axis=1) / unit_output),
        output=rig.output, output_unit=rig.output_unit, source=source, n_units=n_units,
    )


def _wire_means(plant: PhysicsPlant) -> tuple[float, float]:
    """The bundle's mean martensite fraction and temperature (°C)."""
    signals = plant.unit_signals()
    return float(signals["martensite_fraction"].mean()), float(signals["temperature_C"].mean())


def check_transformation(rig: Rig, wires: np.ndarray, hold_periods: int) -> None:
    """Refuse a rig whose wires do not turn :data:`MIN_TRANSFORMED` of themselves to austenite
    when heated, or back when cooled, naming the likely cause. ``wires``: the mean martensite
    fraction and temperature (°C) at the start and after each period, ``(2 hold + 1, 2)``."""
    shed, regained, hot, cold = _transformed(wires)
    periods = f"{hold_periods} control periods of {rig.control_period_s:g} s"
    if shed < MIN_TRANSFORMED:
        raise CalibrationError(f"heated for {periods}, the {rig.scene} rig's wires turn {shed:.0%} of their "
                               f"martensite to austenite (a usable model needs {MIN_TRANSFORMED:.0%}): likely "
                               f"{_heating_cause(rig, hot)}")
    if regained < MIN_TRANSFORMED:
        raise CalibrationError(f"cooled for {periods}, the {rig.scene} rig's wires turn {regained:.0%} back to "
                               f"martensite (a usable model needs {MIN_TRANSFORMED:.0%}): likely "
                               f"{_cooling_cause(rig, cold)}")


def _transformed(wires: np.ndarray) -> tuple[float, float, float, float]:
    """The martensite fraction heating turned to austenite and cooling turned back, and the
    temperatures (°C) at the end of each (``wires`` as :func:`check_transformation` takes them)."""
    xi, temperature, hot = wires[:, 0], wires[:, 1], (len(wires) - 1) // 2
    return xi[0] - xi[hot], xi[-1] - xi[hot], temperature[hot], temperature[-1]


def _heating_cause(rig: Rig, reached: float) -> str:
    """Why heated wires do not transform (enough, or in time), given the temperature reached (°C)."""
    hold, current, holding = rig.hold_temperature_C, rig.heater_current_A, _holding_current_A(rig)
    if reached >= hold - SETTLED_K:
        return (f"the hold temperature {hold:g} °C is below their A_f under this load (the datasheet's "
                f"{_datasheet(rig, rig.wire.austenite_finish_K)}, higher under more stress); "
                "raise hold_temperature_C")
    if rig.drive == "voltage" and rig.supply_voltage_V < _holding_voltage_V(rig):
        return (f"the supply voltage {rig.supply_voltage_V:g} V is too low for the {hold:g} °C hold (the wires "
                f"reach {reached:.1f} °C; holding {hold:g} °C in still air takes {holding:.2f} A, "
                f"{_holding_voltage_V(rig):.2f} V across a hot wire); raise supply_voltage_V")
    if rig.drive == "current" and current < holding:
        return (f"the heater current {current:g} A is too low for the {hold:g} °C hold (the wires reach "
                f"{reached:.1f} °C; holding {hold:g} °C in still air takes {holding:.2f} A); raise heater_current_A")
    return (f"the control period {rig.control_period_s:g} s is too short to heat them (they reach {reached:.1f} °C "
            f"of the {hold:g} °C hold); raise control_period_s")


def _cooling_cause(rig: Rig, reached: float) -> str:
    """Why cooled wires do not transform back (enough, or in time), given the temperature reached (°C)."""
    ambient = rig.wire.ambient_temperature_K - ZERO_CELSIUS_K
    if reached > ambient + SETTLED_K:
        return (f"the control period {rig.control_period_s:g} s is too short to cool them (they reach "
                f"{reached:.1f} °C of the {ambient:g} °C ambient); raise control_period_s")
    return (f"the ambient {ambient:g} °C is too warm for them to turn back (the datasheet's M_s is "
            f"{_datasheet(rig, rig.wire.martensite_start_K)}, lower under less stress); lower ambient_temperature_C")


def _datasheet(rig: Rig, kelvin) -> str:
    """A transformation temperature of the nominal wire at the stress it is given at."""
    return f"{float(np.mean(kelvin)) - ZERO_CELSIUS_K:g} °C at {rig.wire.transformation_stress_Pa / 1e6:g} MPa"


def _holding_current_A(rig: Rig) -> float:
    """The current that holds a nominal austenite wire at the hold temperature in still air."""
    w = rig.wire
    hold = rig.hold_temperature_C + ZERO_CELSIUS_K
    h = float(np.mean(sma.convection_W_m2K(w, hold)))                 # h(T) at the hold (eq T)
    loss_W_m = h * np.pi * w.diameter_m * (hold - w.ambient_temperature_K)
    return float(np.sqrt(loss_W_m * w.area_m2 / w.resistivity_austenite_ohm_m))


def _holding_voltage_V(rig: Rig) -> float:
    """The supply voltage whose full duty holds that wire (austenite, at the installation
    strain) at the hold temperature: the holding current times its resistance."""
    w = rig.wire
    return _holding_current_A(rig) * float(np.mean(sma.wire_resistance_ohm(w, 0.0, w.pre_strain)))


def check_contrast(rig: Rig, contracted: float, relaxed: float, n_units: int, wires: np.ndarray) -> None:
    """Refuse a unit output that hardly changes (:data:`MIN_SWING`: the wrong output) or whose
    contrast (contracted − relaxed) / contracted is below :data:`MIN_CONTRAST`, naming the
    likely cause from ``wires`` (as :func:`check_transformation` takes them)."""
    output, unit = rig.output, rig.output_unit
    both = (f"all units contracted ({n_units * contracted:.4g} {unit}) and relaxed ({n_units * relaxed:.4g} "
            f"{unit}) in the {rig.scene} scene")
    scale = max(abs(contracted), abs(relaxed))
    if not abs(contracted - relaxed) > MIN_SWING * scale:
        raise CalibrationError(f"the {output} output hardly changes between {both}: nothing to control; measure "
                               "another output (Rig.output, e.g. 'position' for a hanging load)")
    contrast = (contracted - relaxed) / scale
    if not contrast >= MIN_CONTRAST:
        shed, regained, hot, cold = _transformed(wires)
        cause = _cooling_cause(rig, cold) if regained < shed else _heating_cause(rig, hot)
        raise CalibrationError(f"the {output} contrast between {both} is {contrast:.2f} of the contracted output, "
                               f"below the {MIN_CONTRAST:g} a usable model needs (heating turns {shed:.0%} of "
                               f"the wires to austenite, cooling {regained:.0%} back): likely {cause}")


def cache_key(rig: Rig, n_units: int = CALIBRATION_UNITS) -> str:
    """What a calibration depends on: the rig's settings, the bundle size and the code
    (:func:`physics_fingerprint`). Sensor noise, latency and threads do not enter it."""
    settings = json.dumps({"rig": rig.as_dict(), "n_units": n_units}, sort_keys=True)
    return hashlib.sha256((settings + physics_fingerprint()).encode()).hexdigest()[:16]


@functools.cache
def physics_fingerprint() -> str:
    """Hash of what a calibration's numbers depend on, so that an edit or an upgrade
    invalidates the cache: every module of this folder, the core modules they import
    (transitively), the MJCF files, and the MuJoCo version."""
    here = Path(__file__).parent
    sources, queue = set(here.glob("*.py")), list(here.glob("*.py"))
    while queue:
        for name in _package_imports(queue.pop()):
            module = here.parent / f"{name}.py"
            if module.is_file() and module not in sources:
                sources.add(module)
                queue.append(module)
    digest = hashlib.sha256(mujoco.__version__.encode())
    for source in sorted(sources) + sorted(Path(str(mjcf.models_dir())).glob("*.xml")):
        digest.update(source.read_bytes())
    return digest.hexdigest()


#: ``from <dots><module> import <names>`` anywhere (after ``;`` or ``:`` too), the names in
#: parentheses (comments in them skipped) or to the end of the statement
_RELATIVE_IMPORT = re.compile(r"\bfrom\s*(\.+)\s*([\w.]*)\s*import\b\s*(\((?:[^)#]|#[^\n]*)*\)|(?:\\\n|[^\n;#])*)")


def _package_imports(source: Path) -> set[str]:
    """The core modules a module imports: ``from ..name``/``from .. import name`` in this
    folder, ``from .name``/``from . import name`` in the core. A text scan (30x faster than
    parsing, which every process would pay before its first calibration) that errs on the
    side of more: an import quoted in a docstring, or an ``as`` alias, only adds a file
    name that may not exist (tested against the parser)."""
    level = 2 if source.parent.name == "physics" else 1
    found = set()
    for dots, module, names in _RELATIVE_IMPORT.findall(source.read_text()):
        if len(dots) == level:
            found |= {module} if module else set(re.findall(r"\w+", re.sub(r"#[^\n]*", " ", names)))
    return {name.split(".")[0] for name in found}


_IN_MEMORY: dict[str, Calibration] = {}


def cached_calibration(rig: Rig) -> Calibration:
    """Calibrate once per rig settings and code version (:func:`cache_key`): in memory, and
    on disk under :func:`cache_dir` (``calibration-<key>.json``)."""
    key = cache_key(rig)
    if key not in _IN_MEMORY:
        _IN_MEMORY[key] = _from_disk_or_calibrate(rig, cache_dir() / f"calibration-{key}.json")
    return _IN_MEMORY[key]


def _from_disk_or_calibrate(rig: Rig, path: Path) -> Calibration:
    """The cached calibration at ``path``; a missing one is computed and written, a damaged
    one is reported (once, naming the file) and replaced."""
    try:
        raw = path.read_bytes()
    except OSError:
        raw = None
    if raw is not None:
        try:                                     # bad UTF-8 and bad JSON are ValueErrors too
            return Calibration.from_dict(json.loads(raw.decode("utf-8")))
        except ValueError as problem:
            _warn_once(f"ignoring the damaged calibration cache {path} ({problem}); recalibrating")
    result = calibrate(rig)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, result.as_dict())
    except OSError as problem:
        _warn_once(f"cannot write the calibration cache in {path.parent} ({problem.strerror or problem}); "
                   "every process will recalibrate: set SMAMUSCLE_CACHE to a writable folder")
    return result


_WARNED: set[str] = set()


def _warn_once(message: str) -> None:
    if message not in _WARNED:
        _WARNED.add(message)
        print(f"smamuscle: {message}", file=sys.stderr)
