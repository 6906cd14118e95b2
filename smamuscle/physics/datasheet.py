"""The wire model beside its datasheet: Dynalloy Flexinol 0.100 mm LT (F1140), in still air.

Each check runs the pure wire model (:mod:`smamuscle.physics.sma`) under the datasheet's
conditions, at a 1 ms step, and returns a :class:`Check`. ``smamuscle datasheet`` prints
them; the physics tests hold them to their bounds.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from . import e3097, sma
from .wire import FLEXINOL_100_LT, ZERO_CELSIUS_K, WireParams

DT_S = 1e-3


@dataclass(frozen=True)
class Check:
    """One row: the model's value against the datasheet's (None where it gives none)."""

    id: str
    model: float
    datasheet: float | None
    unit: str
    conditions: str

    def to_json(self) -> dict:
        return asdict(self)


def first_time(mask: np.ndarray, dt_s: float = DT_S) -> float:
    """Time at the end of the first step where ``mask`` holds."""
    if not mask.any():
        raise ValueError("the level is never reached")
    return (int(np.argmax(mask)) + 1) * dt_s


def resistance_ohm_per_m(params: WireParams) -> float:
    """Austenite resistance per metre, ρ_A / A."""
    return float(params.resistivity_austenite_ohm_m / params.area_m2)


def step_at_stress(params: WireParams, state: sma.SMAState, current_A, stress_Pa, dt_s: float = DT_S,
                   iterations: int = 30, tolerance_Pa: float = 1e-3):
    """One step of a wire under a dead load: the strain at which the step ends at
    ``stress_Pa`` (eq C), by regula falsi (Illinois) on the end-of-step stress, which rises
    with the strain. The bracket is the strain of an austenite and of an oriented martensite
    wire at that stress, padded for the step's temperature change. (Fixed-point iteration
    on the strain diverges where the transformation's stress feedback is strong.) Returns
    ``(state, strain)``."""
    T = state.temperature_K
    low = sma.strain_for_stress(params, stress_Pa, T, 0.0, 0.0) - 2e-3
    high = sma.strain_for_stress(params, stress_Pa, T, 1.0, 1.0) + 2e-3

    def excess(strain):
        new, _ = sma.step(params, state, current_A, strain, dt_s)
        return new, sma.stress_Pa(params, strain, new.temperature_K, new.martensite_fraction,
                                  new.detwinned_fraction) - stress_Pa

    f_low, f_high = excess(low)[1], excess(high)[1]
    if np.any(f_low > 0) or np.any(f_high < 0):
        raise ArithmeticError("datasheet.step_at_stress: the dead load is outside the strain bracket")
    side = np.zeros(np.shape(f_low))
    for _ in range(iterations):
        strain = (low * f_high - high * f_low) / (f_high - f_low)
        new, f = excess(strain)
        if np.all(np.abs(f) <= tolerance_Pa):
            break
        above = f > 0
        high, f_high = np.where(above, strain, high), np.where(above, f, f_high)
        low, f_low = np.where(above, low, strain), np.where(above, f_low, f)
        # Illinois: halve the value at the end that stayed, so the bracket closes from both sides
        f_low = np.where(above & (side > 0), 0.5 * f_low, f_low)
        f_high = np.where(~above & (side < 0), 0.5 * f_high, f_high)
        side = np.where(above, 1.0, -1.0)
    return new, strain


def dead_load_cycle(params: WireParams, load_N: float = FLEXINOL_100_LT.pull_force_N, steps: int = 8000,
                    cool: bool = True):
    """A wire hanging from ``load_N``, cold and oriented by it (as after cooling under that
    load), heated at the rated current until fully contracted, then (``cool``) cooled.
    Returns the strain per step and the step the current stopped."""
    sigma = load_N / params.area_m2
    state = sma.initial_state(params, (1,), sma.oriented_share(params, sigma))
    strain, off = [], None
    for k in range(steps):
        heating = off is None
        state, eps = step_at_stress(params, state, params.rated_current_A if heating else 0.0, sigma)
        strain.append(eps[0])
        if heating and state.martensite_fraction[0] < 1e-12:
            off = k + 1
            if not cool:
                break
    if off is None:
        raise ValueError(f"the wire never fully contracts under {load_N:g} N at {params.rated_current_A:g} A; "
                         "raise its rated current (rated_current_mA in a wire file)")
    return np.array(strain), off


def dead_load_times(params: WireParams, load_N: float = FLEXINOL_100_LT.pull_force_N) -> tuple[float, float, float]:
    """(90 % contraction time, 90 % relaxation time after the current stops, stroke) under
    ``load_N`` (default the datasheet's pull)."""
    strain, off = dead_load_cycle(params, load_N)
    stroke = strain[0] - strain[off - 1]
    contraction = first_time(strain <= strain[0] - 0.9 * stroke)
    relaxation = first_time(strain[off:] >= strain[off - 1] + 0.9 * stroke)
    return contraction, relaxation, float(stroke)


#: the bias stresses of the stroke table (README): none, half and all of the ~70 MPa reset
#: bias, and the datasheet's 172 MPa working stress
STROKE_BIAS_MPA = (0.0, 35.0, 70.0, 172.0)


def stroke_against_bias(params: WireParams, bias_MPa=STROKE_BIAS_MPA) -> list[tuple[float, float]]:
    """(bias in MPa, stroke in % of length): the contraction of a wire heated under a dead
    bias after cooling under it; thermal expansion makes it slightly negative without a bias."""
    strokes = []
    for bias in bias_MPa:
        strain, off = dead_load_cycle(params, bias * 1e6 * params.area_m2, cool=False)
        strokes.append((bias, 100 * float(strain[0] - strain[off - 1])))
    return strokes


def isometric_cycle(params: WireParams, heat_s: float = 1.5, total_s: float = 6.0):
    """A wire held at its pre-strain (rigid load cell), trained there: rated current for
    ``heat_s``, then off.
    Returns the tension per step, the steps heated and the cold tension."""
    n, n_on = int(round(total_s / DT_S)), int(round(heat_s / DT_S))
    state = sma.initial_state(params, (1,), sma.trained_detwinned_fraction(params, params.pre_strain))
    cold = float(sma.tension_N(params, params.pre_strain, state.temperature_K, state.martensite_fraction,
                               state.detwinned_fraction)[0])
    force = []
    for k in range(n):
        state, tension = sma.step(params, state, params.rated_current_A if k < n_on else 0.0,
                                  params.pre_strain, DT_S)
        force.append(tension[0])
    return np.array(force), n_on, cold


def isometric_times(params: WireParams) -> tuple[float, float, float]:
    """(pull after 1.5 s at the rated current, 90 % rise time, 90 % fall time after it stops)."""
    force, n_on, cold = isometric_cycle(params)
    hot = force[n_on - 1]
    rise = first_time(force >= cold + 0.9 * (hot - cold))
    fall = first_time(force[n_on:] <= cold + 0.1 * (hot - cold))
    return float(hot), rise, fall


def checks(params: WireParams | None = None) -> list[Check]:
    """Every row, for ``params`` (default: the default wire)."""
    p = WireParams() if params is None else params
    sheet = FLEXINOL_100_LT
    contraction, relaxation, stroke = dead_load_times(p)
    pull, rise, fall = isometric_times(p)
    air = f"still air at {p.ambient_temperature_K - 273.15:g} °C"
    load = f"{p.rated_current_A * 1e3:g} mA, hanging {sheet.pull_force_N:.2f} N (143 g), {air}"
    return [
        Check("resistance_ohm_per_m", resistance_ohm_per_m(p), sheet.resistance_ohm_per_m, "Ω/m",
              f"{p.diameter_m * 1e3:.3g} mm wire, austenite resistivity"),
        Check("contraction_time_s", contraction, sheet.contraction_time_s, "s", f"90 % of the stroke, {load}"),
        Check("relaxation_time_s", relaxation, sheet.off_time_s, "s",
              f"90 % back after the current stops, {load}"),
        Check("pull_force_N", pull, sheet.pull_force_N, "N",
              f"isometric (held at its pre-strain), after 1.5 s at {p.rated_current_A * 1e3:g} mA, {air}"),
        Check("stroke_percent", 100 * stroke, sheet.stroke_percent, "%", f"full contraction, {load}"),
        Check("isometric_rise_time_s", rise, None, "s", "90 % of the isometric pull, same conditions"),
        Check("isometric_fall_time_s", fall, None, "s", "90 % back after the current stops, isometric"),
    ]


# --- the virtual constant-force thermal cycle (ASTM E3097-style; `smamuscle wire test`) ---------

#: the furnace's temperature step: eq P and eq D have no rate, so it sets the sampling only
CYCLE_STEP_K = 0.1


def ramp(start: float, end: float, step: float = CYCLE_STEP_K) -> np.ndarray:
    """``start`` to ``end`` (both included) in equal steps of at most ``step``."""
    return np.linspace(start, end, max(1, int(np.ceil(abs(end - start) / step))) + 1)


def furnace_programme(low: float, high: float, step: float = CYCLE_STEP_K) -> np.ndarray:
    """The furnace temperatures of one cycle: ``low`` up to ``high`` and back."""
    up = ramp(low, high, step)
    return np.concatenate([up, up[-2::-1]])


def constant_load_cycle(params: WireParams, stresses_Pa, temperatures_K) -> np.ndarray:
    """Wires under dead loads ``stresses_Pa`` (one each) in a furnace that follows
    ``temperatures_K`` (:func:`sma.step_at_temperature`). Each starts as a conditioned test
    wire: austenite 5 K above A_f at the highest stress, cooled under its load to the first
    temperature. Returns the strain per temperature and stress, shape (samples, stresses)."""
    stress = np.asarray(stresses_Pa, dtype=np.float64)
    top_af = transformation_span_C(params, stress / 1e6)[0] + ZERO_CELSIUS_K
    state = sma.SMAState(*(np.full(stress.shape, v) for v in (top_af + 5.0, 0.0, 0.0)))
    for T in ramp(state.temperature_K[0], temperatures_K[0])[1:]:          # the conditioning
        state, _ = sma.step_at_temperature(params, state, T, stress)
    strain = []
    for T in temperatures_K:
        state, eps = sma.step_at_temperature(params, state, T, stress)
        strain.append(eps)
    return np.array(strain)


def major_loop_strain(params: WireParams, stresses_Pa, temperatures_K) -> np.ndarray:
    """:func:`constant_load_cycle` of a major loop in closed form: heating from below every
    class's M_f to above every A_f and back, each class sits on its bound (eq P), ξ is
    their mean and η = g(σ) ξ (eq D: martensite formed under the load is oriented by it,
    and reverts in proportion). ``temperatures_K`` rises to its hottest sample, then falls.
    Shape (samples, stresses); the fit evaluates loops with it (tests hold it to the cycle)."""
    c, k = sma._coefficients(params, 1.0), sma._kinetics(params)
    T = np.asarray(temperatures_K, dtype=np.float64)[:, None]
    stress = np.asarray(stresses_Pa, dtype=np.float64)[None, :]
    heating = (np.arange(T.shape[0]) <= np.argmax(T[:, 0]))[:, None]
    heating_k, cooling_k = sma._offsets(k, np.maximum(stress, 0.0))
    x = (T - stress * c.inv_CA - c.a_s)[..., None] - heating_k
    y = (c.m_s - T + stress * c.inv_CM)[..., None] + cooling_k
    xi = np.where(heating, 1.0 - sma._progress(x * c.gA)[0].mean(axis=-1), sma._progress(y * c.gM)[0].mean(axis=-1))
    return sma.strain_for_stress(params, stress, T, xi, sma.oriented_share(params, stress) * xi)


def transformation_span_C(params: WireParams, stresses_MPa) -> tuple[float, float]:
    """(A_f at the highest stress, M_f at the lowest), °C, of the last class to transform
    each way (eq P): a cycle from below the second to above the first is a major loop."""
    stress = np.asarray(stresses_MPa, dtype=np.float64)
    _, a_f, _, m_f = (np.asarray(t) for t in params.zero_stress_temperatures_K())
    heating, cooling = params.class_offsets_K(stress.max() * 1e6)[0], params.class_offsets_K(stress.min() * 1e6)[1]
    top_af = np.max(a_f) + heating.max() + stress.max() * 1e6 / params.clausius_austenite_Pa_K - ZERO_CELSIUS_K
    low_mf = np.min(m_f) + cooling.min() + stress.min() * 1e6 / params.clausius_martensite_Pa_K - ZERO_CELSIUS_K
    return float(top_af), float(low_mf)


def thermal_cycle_rows(params: WireParams, stresses_MPa, low_C: float = 30.0, high_C: float = 140.0) -> list[dict]:
    """`smamuscle wire test`: per stress, the E3097 quantities of the loop (:mod:`e3097`) and
    the loop itself, JSON-ready. The cycle must span the wire's bands at every stress
    (start below its M_f, top above its A_f, stress-shifted by eq P), else a ValueError;
    the tails of its transformation classes beyond them may be cut (:func:`transformation_span_C`)."""
    stress = np.asarray(stresses_MPa, dtype=np.float64)
    _, a_f, _, m_f = params.zero_stress_temperatures_K()          # the wire's own bands (its file's A_f, M_f)
    top_af = a_f + stress.max() * 1e6 / params.clausius_austenite_Pa_K - ZERO_CELSIUS_K
    low_mf = m_f + stress.min() * 1e6 / params.clausius_martensite_Pa_K - ZERO_CELSIUS_K
    if not low_C < low_mf:
        raise ValueError(f"the cycle starts at {low_C:g} °C, not below M_f at {stress.min():g} MPa ({low_mf:.1f} °C): "
                         "the wire would not start all martensite; start colder (--from-C)")
    if not high_C > top_af:
        raise ValueError(f"the cycle tops at {high_C:g} °C, not above A_f at {stress.max():g} MPa ({top_af:.1f} °C): "
                         "the wire would not finish its stroke; heat further (--to-C)")
    programme_C = furnace_programme(low_C, high_C)
    strain = constant_load_cycle(params, stress * 1e6, programme_C + ZERO_CELSIUS_K)
    rows = []
    for sigma, eps in zip(stress, strain.T):
        loop = e3097.characterise(programme_C, eps)
        rows.append({"stress_MPa": float(sigma), "actuation_strain_percent": 100 * loop.actuation_strain,
                     "heating_C": loop.heating, "cooling_C": loop.cooling, "width_K": loop.width,
                     "tangent_C": loop.tangent,
                     "curve": {"temperature_C": programme_C.tolist(), "strain": eps.tolist()}})
    return rows
