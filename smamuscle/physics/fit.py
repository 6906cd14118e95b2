"""A wire fitted to measured constant-stress thermal cycles (`smamuscle wire fit`).

Measured loops → features → parameters:

1. :func:`read_loop` reads one heating-then-cooling cycle at one stress per file
   (columns found by header name, comma or whitespace separated) and refuses bad data in
   one line naming the file and line (:class:`DataError`).
2. The features of each loop are its E3097 crossings (:mod:`e3097`: where the normalised
   strain passes 0.9 / 0.5 / 0.1 on heating and 0.1 / 0.5 / 0.9 on cooling) and its stroke.
3. :func:`fit_wire` finds the model's parameters (:data:`PARAMETERS`) whose major loops
   (:func:`datasheet.major_loop_strain`, the virtual cycle of `wire test` in closed form)
   reproduce those features in least squares: the band ends A_s, A_f, M_s, M_f, the
   slopes C_A, C_M, the class spreads and their growth with stress, ε_L and σ_f, from a
   few starts, each with the growth free and held at 0 (docs/physics.md §3, fitting a
   wire). A new kinetics or constitutive law changes :func:`wire_from` and
   :func:`parameters_of` only.

Not fitted (not determined by loops with a free strain offset per file): the moduli, the
thermal expansion, the detwinning start σ_s, and everything thermal; they keep ``base``'s.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..progress import ProgressBar
from . import datasheet, e3097
from .wire import ZERO_CELSIUS_K, WireParams

#: accepted header names per column (case-insensitive); the stress is in MPa, the strain in m/m
COLUMNS = {"temperature": ("temperature_c", "temperature"), "strain": ("strain",),
           "stress": ("stress_mpa", "stress")}
#: a file's stress may wander this far from its median (a running mean of WINDOW samples)
STRESS_TOLERANCE, WINDOW = 0.10, 25
#: the smallest band width and A_s⁰ − M_s⁰ gap the fit allows, K (WireParams wants them > 0)
MIN_GAP_K = 0.5
#: the fields a fit sets (the rest keep the base wire's values and sources)
FITTED_FIELDS = ("austenite_start_K", "austenite_finish_K", "martensite_start_K", "martensite_finish_K",
                 "clausius_austenite_Pa_K", "clausius_martensite_Pa_K", "transition_spread_low_K",
                 "transition_spread_high_K", "transition_spread_low_growth_K_Pa",
                 "transition_spread_high_growth_K_Pa", "max_recoverable_strain", "detwinning_finish_Pa")


class DataError(ValueError):
    """Bad measured data: the message starts with ``FILE:LINE:``."""


@dataclass(frozen=True)
class Measured:
    """One measured loop: its samples, its stress (the median, MPa) and its E3097 features."""

    path: Path
    temperature_C: np.ndarray
    strain: np.ndarray
    stress_MPa: float
    loop: e3097.Loop


@dataclass(frozen=True)
class Residual:
    """Measured − fitted, per file: crossings in K, stroke and strain RMS in % strain."""

    path: Path
    stress_MPa: float
    heating_K: dict
    cooling_K: dict
    stroke_percent: float
    strain_rms_percent: float


@dataclass(frozen=True)
class Fit:
    wire: WireParams
    residuals: tuple
    notes: tuple


# --- reading ------------------------------------------------------------------------------------

def read_loop(path) -> Measured:
    """The loop in ``path``, checked (module docstring); a DataError names the file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as problem:
        raise DataError(f"{path}:1: cannot read it as text: {getattr(problem, 'strerror', None) or problem}") from None
    rows = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip() and not line.startswith("#")]
    if not rows:
        raise DataError(f"{path}:1: empty; expected a header (temperature_C, strain, stress_MPa) and rows")
    (header_line, header), body = rows[0], rows[1:]
    split = (lambda s: [c.strip() for c in s.split(",")]) if "," in header else str.split
    index = _columns(path, header_line, split(header))
    data = np.array([_numbers(path, n, split(line), index) for n, line in body]).reshape(-1, 3)
    lines = np.array([n for n, _ in body])
    stress = _stress(path, data[:, 2], lines)
    loop = _cycle(path, data[:, 0], data[:, 1], lines)
    return Measured(path, data[:, 0], data[:, 1], stress, loop)


def _columns(path, line, names) -> list[int]:
    """The positions of temperature, strain and stress in the header."""
    lower = [name.lower() for name in names]
    found = []
    for role, accepted in COLUMNS.items():
        hit = next((lower.index(a) for a in accepted if a in lower), None)
        if hit is None:
            raise DataError(f"{path}:{line}: no {role} column ({' or '.join(accepted)}, any case); "
                            f"the header has {', '.join(names) or 'nothing'}")
        found.append(hit)
    return found


def _numbers(path, line, cells, index) -> list[float]:
    """Temperature, strain and stress of one row, finite numbers."""
    if len(cells) <= max(index):
        raise DataError(f"{path}:{line}: {len(cells)} cells, the header needs {max(index) + 1}")
    values = []
    for role, i in zip(COLUMNS, index):
        try:
            value = float(cells[i])
        except ValueError:
            raise DataError(f"{path}:{line}: the {role} {cells[i]!r} is not a number") from None
        if not np.isfinite(value):
            raise DataError(f"{path}:{line}: the {role} is {cells[i]}; every value must be finite")
        values.append(value)
    return values


def _stress(path, stress, lines) -> float:
    """The file's stress (median, MPa), > 0 and constant: a running mean of WINDOW samples
    (load-cell noise averages out) stays within STRESS_TOLERANCE of it."""
    median = float(np.median(stress)) if stress.size else 0.0
    if not median > 0:
        raise DataError(f"{path}:{lines[0] if lines.size else 1}: the stress must be > 0 MPa (tension); "
                        f"its median is {median:g}")
    window = min(WINDOW, stress.size)
    mean = np.convolve(stress, np.ones(window) / window, mode="valid")
    off = np.flatnonzero(np.abs(mean - median) > STRESS_TOLERANCE * median)
    if off.size:
        at = off[0] + window // 2
        raise DataError(f"{path}:{lines[at]}: the stress is {mean[off[0]]:.4g} MPa here, more than "
                        f"{STRESS_TOLERANCE:.0%} from the file's {median:.4g} MPa; one file is one constant stress")
    return median


def _cycle(path, temperature, strain, lines) -> e3097.Loop:
    """The loop's features; a DataError unless it heats then cools through the transformation."""
    if temperature.size < 3:
        raise DataError(f"{path}:{lines[-1] if lines.size else 1}: {temperature.size} rows; a loop needs a heating "
                        "and a cooling branch")
    loop = e3097.characterise(temperature, strain)
    crossings = [*loop.heating.values(), *loop.cooling.values()]
    if not (loop.actuation_strain > 0 and np.all(np.isfinite(crossings))):
        top = int(np.argmax(temperature))
        missing = "heating" if not np.all(np.isfinite(list(loop.heating.values()))) or top == 0 else "cooling"
        raise DataError(f"{path}:{lines[-1]}: not one full cycle: the {missing} branch does not pass through the "
                        f"transformation (the strain must fall on heating to the hottest row, line {lines[top]}, and "
                        "come back on cooling)")
    return loop


# --- features and the model's parameters ----------------------------------------------------------

def features(heating: dict, cooling: dict) -> np.ndarray:
    """The six crossings of a loop, heating 0.9/0.5/0.1 then cooling 0.1/0.5/0.9 (°C)."""
    return np.array([*heating.values(), *cooling.values()], dtype=float)


#: the parameters the fit moves, in order, with their units (°C at zero stress, K, K/MPa, %, MPa)
PARAMETERS = ("M_s⁰ (°C)", "A_s⁰ − M_s⁰ beyond the narrowest class (K)", "A band (K)", "M band (K)",
              "1/C_M (K/MPa)", "1/C_A − 1/C_M (K/MPa)", "spread below (K)", "spread above (K)", "ε_L (%)",
              "σ_f (MPa)", "spread below, growth (K/MPa)", "spread above, growth (K/MPa)")
LOWER = np.array([-np.inf, MIN_GAP_K, 1.0, 1.0, 1e-3, -0.05, 0.0, 0.0, 0.5, -np.inf, 0.0, 0.0])
UPPER = np.array([np.inf, np.inf, 80.0, 80.0, 1.0, 0.5, 40.0, 40.0, 8.0, 400.0, 0.5, 0.5])
#: the last GROWTHS parameters (the spreads' growth with stress) are released last (:func:`fit_wire`)
GROWTHS = 2
#: the parameters' typical scales (the optimiser's steps)
SCALE = np.array([5.0, 5.0, 5.0, 5.0, 0.02, 0.01, 2.0, 2.0, 0.5, 20.0, 0.01, 0.01])
#: a stroke residual of 0.1 % strain weighs as much as 1 K at a crossing
STROKE_WEIGHT = 1000.0


def wire_from(p, base: WireParams, sources: dict | None = None) -> WireParams:
    """``base`` with the fitted parameters ``p`` (:data:`PARAMETERS`): the band ends at its
    transformation stress, C_A, C_M, the class spreads and their growth, ε_L and σ_f."""
    m_s0, gap, band_a, band_m, k_m, dk, low, high, strain_percent, sigma_f, low_growth, high_growth = p
    k_a, sigma_r = k_m + dk, base.transformation_stress_Pa / 1e6
    narrowest = base.replace(transition_spread_low_K=low, transition_spread_high_K=high).class_offsets_K()
    a_s0 = m_s0 + gap - float(np.min(narrowest[0] - narrowest[1]))
    a_s, m_s = a_s0 + sigma_r * k_a + ZERO_CELSIUS_K, m_s0 + sigma_r * k_m + ZERO_CELSIUS_K
    return base.replace(austenite_start_K=a_s, austenite_finish_K=a_s + band_a, martensite_start_K=m_s,
                        martensite_finish_K=m_s - band_m, clausius_austenite_Pa_K=1e6 / k_a,
                        clausius_martensite_Pa_K=1e6 / k_m, transition_spread_low_K=low,
                        transition_spread_high_K=high, transition_spread_low_growth_K_Pa=low_growth / 1e6,
                        transition_spread_high_growth_K_Pa=high_growth / 1e6,
                        max_recoverable_strain=strain_percent / 100,
                        detwinning_finish_Pa=sigma_f * 1e6,
                        sources={**base.sources, **(sources or {})})


def parameters_of(wire: WireParams) -> np.ndarray:
    """The inverse of :func:`wire_from`: ``wire``'s values of :data:`PARAMETERS`."""
    a_s0, a_f0, m_s0, m_f0 = (float(np.mean(t)) - ZERO_CELSIUS_K for t in wire.zero_stress_temperatures_K())
    heating, cooling = wire.class_offsets_K()
    k_a, k_m = 1e6 / wire.clausius_austenite_Pa_K, 1e6 / wire.clausius_martensite_Pa_K
    return np.array([m_s0, a_s0 - m_s0 + float(np.min(heating - cooling)), a_f0 - a_s0, m_s0 - m_f0, k_m, k_a - k_m,
                     wire.transition_spread_low_K, wire.transition_spread_high_K,
                     100 * wire.max_recoverable_strain, wire.detwinning_finish_Pa / 1e6,
                     1e6 * wire.transition_spread_low_growth_K_Pa, 1e6 * wire.transition_spread_high_growth_K_Pa])


def cycle_range_C(wire: WireParams, stresses_MPa, low_C: float, high_C: float) -> tuple[float, float]:
    """(start, top) of a virtual cycle: the data's, widened to span the bands at every stress."""
    top, bottom = datasheet.transformation_span_C(wire, stresses_MPa)
    return min(low_C, bottom - 2.0), max(high_C, top + 2.0)


def virtual_rows(wire: WireParams, stresses_MPa, low_C: float, high_C: float) -> list[dict]:
    """`wire test`'s rows for ``wire`` over the data's range (widened where it must)."""
    return datasheet.thermal_cycle_rows(wire, stresses_MPa, *cycle_range_C(wire, stresses_MPa, low_C, high_C))


def loop_features(wire: WireParams, stresses_MPa, low_C: float, high_C: float) -> np.ndarray:
    """The six crossings (°C) and the stroke (m/m) of each stress's major loop, rows per
    stress, from :func:`datasheet.major_loop_strain` (the virtual cycle in closed form)."""
    programme = datasheet.furnace_programme(*cycle_range_C(wire, stresses_MPa, low_C, high_C))
    strain = datasheet.major_loop_strain(wire, np.asarray(stresses_MPa) * 1e6, programme + ZERO_CELSIUS_K)
    rows = []
    for eps in strain.T:
        loop = e3097.characterise(programme, eps)
        rows.append([*features(loop.heating, loop.cooling), loop.actuation_strain])
    return np.array(rows)


def fit_wire(loops, base: WireParams | None = None, progress: bool = False) -> Fit:
    """The wire whose major loops reproduce the measured crossings and strokes in least
    squares (module docstring); ValueError with fewer than two stresses 10 % apart.
    ``progress``: a bar of the least-squares fits on a terminal's stderr."""
    base = WireParams() if base is None else base
    stresses = [m.stress_MPa for m in loops]
    if max(stresses) <= (1 + STRESS_TOLERANCE) * min(stresses):
        raise ValueError(f"every file is at about {np.median(stresses):.4g} MPa; C_A and C_M need loops at two "
                         f"stresses more than {STRESS_TOLERANCE:.0%} apart")
    measured = np.array([[*features(m.loop.heating, m.loop.cooling), m.loop.actuation_strain] for m in loops])
    low, high = min(m.temperature_C.min() for m in loops), max(m.temperature_C.max() for m in loops)
    weights = np.array([1.0] * 6 + [STROKE_WEIGHT])

    def misses(p):
        try:
            wire = wire_from(p, base)
        except ValueError:                         # bands that overlap: far from any data
            return np.full(measured.size, 1e3)
        return ((loop_features(wire, stresses, low, high) - measured) * weights).ravel()

    def fixed(q):                                  # spreads of one length at every stress
        return misses(np.r_[q, np.zeros(GROWTHS)])

    # the crossings have local minima: a few starts, each with the spreads' growth free and
    # without it; the best without it is then released too, so growth never fits worse
    starts = list(_starts(measured, stresses, base))
    with ProgressBar(2 * len(starts) + 1, "fits", progress, "wire fit") as bar:
        def solve(fun, start):
            n = len(start)
            found = least_squares(fun, start, bounds=(LOWER[:n], UPPER[:n]), x_scale=SCALE[:n], diff_step=1e-3)
            bar.set_done(bar.done + 1)
            return found

        simplest = min((solve(fixed, start[:-GROWTHS]) for start in starts), key=lambda found: found.cost)
        best = min((solve(misses, start) for start in [*starts, np.r_[simplest.x, np.zeros(GROWTHS)]]),
                   key=lambda found: found.cost)
    # the optimiser keeps strictly inside the bounds: within 1e-6 of its scale of one, a parameter is at it
    at = np.where(best.x - LOWER <= 1e-6 * SCALE, LOWER, np.where(UPPER - best.x <= 1e-6 * SCALE, UPPER, best.x))
    wire = wire_from(at, base, _sources(base, loops))
    rows = virtual_rows(wire, stresses, low, high)
    return Fit(wire, tuple(residual(m, r) for m, r in zip(loops, rows)), ())


def _starts(measured, stresses, base: WireParams):
    """First guesses: each branch's 0.5 crossings on a line in the stress (C_A, C_M), ε_L
    from the mean stroke, σ_f below the lowest stress, and a grid of bands and spreads."""
    s = np.asarray(stresses, dtype=float)
    heat, cool = np.polyfit(s, measured[:, 1], 1), np.polyfit(s, measured[:, 4], 1)
    span_a, span_m = np.mean(measured[:, 2] - measured[:, 0]), np.mean(measured[:, 3] - measured[:, 5])
    k_a, k_m = max(heat[0], 2e-3), max(cool[0], 2e-3)
    m_s0 = cool[1] + 0.5 * span_m * 0.6
    a_s0 = heat[1] - 0.5 * span_a * 0.6
    for band, low, high in itertools.product((0.3, 0.6), (0.2, 0.45), (0.1, 0.3)):
        yield np.clip([m_s0, max(a_s0 - m_s0, MIN_GAP_K + 1), band * span_a, band * span_m, k_m, k_a - k_m,
                       low * span_a, high * span_a, 100 * np.mean(measured[:, 6]),
                       min(base.detwinning_finish_Pa / 1e6, 0.8 * min(stresses)), 0.0, 0.0], LOWER, UPPER)


def residual(loop: Measured, row: dict) -> Residual:
    """Measured − virtual for one file (the row of :func:`virtual_rows` at its stress)."""
    heating = {k: loop.loop.heating[k] - row["heating_C"][k] for k in loop.loop.heating}
    cooling = {k: loop.loop.cooling[k] - row["cooling_C"][k] for k in loop.loop.cooling}
    stroke = 100 * loop.loop.actuation_strain - row["actuation_strain_percent"]
    return Residual(loop.path, loop.stress_MPa, heating, cooling, stroke, strain_rms_percent(loop, row["curve"]))


def strain_rms_percent(loop: Measured, curve: dict) -> float:
    """RMS of measured − virtual strain at the measured temperatures, branch by branch, after
    removing the mean difference (the file's strain offset is free), in % strain."""
    branches = zip(e3097.split(loop.temperature_C, loop.strain), e3097.split(curve["temperature_C"], curve["strain"]))
    gaps = []
    for (t, e), (tv, ev) in branches:
        order = np.argsort(tv, kind="stable")
        gaps.append(e - np.interp(t, tv[order], ev[order]))
    gap = np.concatenate(gaps)
    return float(100 * np.sqrt(np.mean((gap - gap.mean()) ** 2)))


def _sources(base: WireParams, loops) -> dict:
    files = ", ".join(f"{m.path.name} at {m.stress_MPa:.0f} MPa" for m in loops)
    fitted = "fitted by smamuscle wire fit to " + files
    at = f" (band ends at {base.transformation_stress_Pa / 1e6:g} MPa)"
    return {name: fitted + (at if name.endswith("_K") and "clausius" not in name else "") for name in FITTED_FIELDS}
