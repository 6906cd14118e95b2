"""Physical parameters of one SMA wire (motor unit): :class:`WireParams`.

Defaults describe a real wire, Dynalloy Flexinol 0.100 mm (0.004 in) LT (70 °C alloy),
from Dynalloy, *Technical Characteristics of Flexinol Actuator Wires* (F1140): 126 Ω/m,
about 200 mA for a ~1 s contraction in still air, pull force 143 g (1.40 N, i.e.
172 MPa), off time 1.1 s (LT), density 6450 kg/m³, resistivity 80 / 100 µΩ·cm
(martensite / austenite), thermal expansion 6.6 / 11.0 ·10⁻⁶/K, transformation
temperatures A_s 68, A_f 78, M_s 52, M_f 42 °C (measured at 172 MPa). Specific and
latent heat are DSC values of commercial NiTi wire (Shaw, Churchill & Iadicola 2008),
convection the Churchill–Chu correlation for a 0.1 mm cylinder in still air. Every
value and its source: docs/physics.md §3; the model: :mod:`smamuscle.physics.sma`.

All temperatures are in kelvin, all quantities SI. Fields that vary from unit to unit
(``diameter_m``, ``length_m`` and the four transformation temperatures) may be arrays
broadcastable to the state shape ``(n_runs, n_units)``; see
:meth:`WireParams.with_variability`.

A wire is also a file (:meth:`WireParams.to_toml`, :meth:`WireParams.from_toml`,
:func:`load_wire`): TOML, one line per field in the units of a datasheet (°C, MPa, mm,
µΩ·cm, ...) with its unit and source, read back bit for bit. The built-in wires ship in
``wires/`` (:data:`BUILT_IN_WIRES`; the default is ``wires/flexinol_100_lt.toml``).
"""
from __future__ import annotations

import dataclasses
import decimal
import difflib
import json
import re
import statistics
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np

from ..params import Param

ZERO_CELSIUS_K = 273.15

#: transformation classes of eq P (with a spread) and the lattice generator that pairs their
#: centre and width quantiles (:meth:`WireParams.class_offsets_K`)
CLASSES, LATTICE = 8, 3
#: the classes' centre and width normal quantiles on that lattice, read-only
Z_CENTRE, Z_WIDTH = (np.array([statistics.NormalDist().inv_cdf((q + 0.5) / CLASSES) for q in order])
                     for order in (range(CLASSES), ((LATTICE * k) % CLASSES for k in range(CLASSES))))
Z_CENTRE.flags.writeable = Z_WIDTH.flags.writeable = False

PER_UNIT_FIELDS = ("diameter_m", "length_m", "austenite_start_K", "austenite_finish_K",
                 "martensite_start_K", "martensite_finish_K")


@dataclass(frozen=True)
class FlexinolDatasheet:
    """Datasheet numbers of Flexinol 0.100 mm LT (Dynalloy F1140), for reality checks."""

    diameter_m: float = 100e-6
    resistance_ohm_per_m: float = 126.0
    pull_force_N: float = 1.40          # 143 g at the recommended 172 MPa
    current_A: float = 0.200            # "approximate current for 1 second contraction"
    contraction_time_s: float = 1.0
    off_time_s: float = 1.1             # LT (70 °C) alloy; 0.9 s for HT
    stroke_percent: float = 4.0         # the middle of the 3-5 % usable for long life


FLEXINOL_100_LT = FlexinolDatasheet()


class FileField(NamedTuple):
    """How a field is written in a wire file: its key and unit; the unit is 10**exponent SI
    units, counted from ``offset`` (°C: 0, 273.15)."""

    key: str
    unit: str
    exponent: int
    group: str
    offset: Decimal = Decimal(0)

    def from_si(self, value: float) -> Decimal:
        """The value in the file's unit, exact: the shortest decimal of ``value``, shifted."""
        return _EXACT.subtract(Decimal(repr(float(value))), self.offset).scaleb(-self.exponent, _EXACT)

    def to_si(self, number) -> float:
        """The SI value of a number read in the file's unit (rounded once, so from_si round-trips)."""
        return float(_EXACT.add(Decimal(number).scaleb(self.exponent, _EXACT), self.offset))


_EXACT = decimal.Context(prec=80)              # decimal arithmetic without rounding, for these values
_CELSIUS = Decimal("273.15")
#: the wire file's keys and units, in the order (and groups) it lists them
FILE_FIELDS = {
    "diameter_m": FileField("diameter_mm", "mm", -3, "Geometry"),
    "length_m": FileField("length_mm", "mm", -3, "Geometry"),
    "density_kg_m3": FileField("density_kg_m3", "kg/m³", 0, "Thermal (eq T)"),
    "specific_heat_J_kgK": FileField("specific_heat_J_kgK", "J/(kg·K)", 0, "Thermal (eq T)"),
    "latent_heat_J_kg": FileField("latent_heat_kJ_kg", "kJ/kg", 3, "Thermal (eq T)"),
    "resistivity_martensite_ohm_m": FileField("resistivity_martensite_uohm_cm", "µΩ·cm", -8, "Thermal (eq T)"),
    "resistivity_austenite_ohm_m": FileField("resistivity_austenite_uohm_cm", "µΩ·cm", -8, "Thermal (eq T)"),
    "convection_W_m2K": FileField("convection_W_m2K", "W/(m²·K)", 0, "Thermal (eq T)"),
    "ambient_temperature_K": FileField("ambient_temperature_C", "°C", 0, "Thermal (eq T)", _CELSIUS),
    "rated_current_A": FileField("rated_current_mA", "mA", -3, "Thermal (eq T)"),
    "austenite_start_K": FileField("austenite_start_C", "°C", 0, "Phase (eq P)", _CELSIUS),
    "austenite_finish_K": FileField("austenite_finish_C", "°C", 0, "Phase (eq P)", _CELSIUS),
    "martensite_start_K": FileField("martensite_start_C", "°C", 0, "Phase (eq P)", _CELSIUS),
    "martensite_finish_K": FileField("martensite_finish_C", "°C", 0, "Phase (eq P)", _CELSIUS),
    "transformation_stress_Pa": FileField("transformation_stress_MPa", "MPa", 6, "Phase (eq P)"),
    "clausius_austenite_Pa_K": FileField("clausius_austenite_MPa_K", "MPa/K", 6, "Phase (eq P)"),
    "clausius_martensite_Pa_K": FileField("clausius_martensite_MPa_K", "MPa/K", 6, "Phase (eq P)"),
    "transition_spread_low_K": FileField("transition_spread_low_K", "K", 0, "Phase (eq P)"),
    "transition_spread_high_K": FileField("transition_spread_high_K", "K", 0, "Phase (eq P)"),
    "transition_spread_low_growth_K_Pa": FileField("transition_spread_low_growth_K_MPa", "K/MPa", -6, "Phase (eq P)"),
    "transition_spread_high_growth_K_Pa": FileField("transition_spread_high_growth_K_MPa", "K/MPa", -6,
                                                    "Phase (eq P)"),
    "width_spread_K": FileField("width_spread_K", "K", 0, "Phase (eq P)"),
    "modulus_austenite_Pa": FileField("modulus_austenite_GPa", "GPa", 9, "Constitutive (eq C)"),
    "modulus_martensite_Pa": FileField("modulus_martensite_GPa", "GPa", 9, "Constitutive (eq C)"),
    "thermal_expansion_austenite_per_K": FileField("thermal_expansion_austenite_ppm_K", "ppm/K", -6,
                                                   "Constitutive (eq C)"),
    "thermal_expansion_martensite_per_K": FileField("thermal_expansion_martensite_ppm_K", "ppm/K", -6,
                                                    "Constitutive (eq C)"),
    "max_recoverable_strain": FileField("max_recoverable_strain_percent", "%", -2, "Orientation (eq D)"),
    "detwinning_start_Pa": FileField("detwinning_start_MPa", "MPa", 6, "Orientation (eq D)"),
    "detwinning_finish_Pa": FileField("detwinning_finish_MPa", "MPa", 6, "Orientation (eq D)"),
    "pre_strain": FileField("pre_strain_percent", "%", -2, "Installation"),
    "installation_temperature_K": FileField("installation_temperature_C", "°C", 0, "Installation", _CELSIUS),
    "rated_stress_Pa": FileField("rated_stress_MPa", "MPa", 6, "Limits"),
}
BY_KEY = {spec.key: name for name, spec in FILE_FIELDS.items()}
#: the fields that describe the wire rather than its physics (not in the calibration key)
DESCRIPTION_FIELDS = ("name", "description", "sources")
#: the installation temperature's value in a file when it is not set (the ambient)
AMBIENT = "ambient"
#: the convection coefficient's value in a file for natural convection at the wire's temperature
CHURCHILL_CHU = "churchill-chu"
#: the fields that may be None, with their word in a file
WORDS = {"installation_temperature_K": AMBIENT, "convection_W_m2K": CHURCHILL_CHU}
#: the default wire's sources, keyed as in docs/physics.md §3
DEFAULT_SOURCES = MappingProxyType({
    "diameter_m": "[D] 0.004 in",
    "length_m": "choice: 100 mm units",
    "density_kg_m3": "[D]",
    "specific_heat_J_kgK": "[S] DSC of NiTi wire (Dulong–Petit 468; [D]'s 0.2 cal/(g·°C) = 837 is 1.8× too high)",
    "latent_heat_J_kg": "[S] DSC of shape-memory wire ([D] quotes 24.2)",
    "resistivity_martensite_ohm_m": "[D] (102 Ω/m at 0.100 mm)",
    "resistivity_austenite_ohm_m": "[D] (127 Ω/m at 0.100 mm; the datasheet gives 126 Ω/m)",
    "convection_W_m2K": "[CC] Churchill & Chu 1975: horizontal cylinder of the wire's diameter in still air, "
                        "at the wire's temperature (air: Incropera & DeWitt Table A.4)",
    "ambient_temperature_K": "[D] room temperature, still air",
    "rated_current_A": "[D] current for a ~1 s contraction",
    "austenite_start_K": "[D] LT alloy, at transformation_stress_MPa",
    "austenite_finish_K": "[D] LT alloy, at transformation_stress_MPa",
    "martensite_start_K": "[D] LT alloy, at transformation_stress_MPa",
    "martensite_finish_K": "[D] LT alloy, at transformation_stress_MPa",
    "transformation_stress_Pa": "[D] working stress (143 g pull); reading the temperatures at it is a choice",
    "clausius_austenite_Pa_K": "[EA] for Flexinol (literature 6–14)",
    "clausius_martensite_Pa_K": "[EA] for Flexinol (literature 6–14)",
    "transition_spread_low_K": "choice: tails like those of measured Flexinol isobaric loops [ML] (their HT "
                               "lot fits 13 K); 2 K keeps [D]'s relaxation time within 20 % (4 K: +23 %)",
    "transition_spread_high_K": "choice: the tails above, as below (the [ML] lot fits 9 K)",
    "transition_spread_low_growth_K_Pa": "choice: tails of one length at every stress ([D] gives one stress; "
                                         "the [ML] lot's lower tails lengthen: smamuscle wire fit)",
    "transition_spread_high_growth_K_Pa": "choice: as the tails below",
    "width_spread_K": "choice: rounds inner loops (reversed half-way through heating, ξ starts back after "
                      "23 K of cooling, not 26 K); not measured yet (first-order reversal curves would)",
    "modulus_austenite_Pa": "[EA] ([B]: 67)",
    "modulus_martensite_Pa": "[EA] ([B]: 26.3)",
    "thermal_expansion_austenite_per_K": "[D]",
    "thermal_expansion_martensite_per_K": "[D]",
    "max_recoverable_strain": "[D] 3–5 % for long life (6.7 at most)",
    "detwinning_start_Pa": "choice: below the ~30 MPa deformation force [D] quotes for cold wire",
    "detwinning_finish_Pa": "[D] cooling (reset) force based on ~70 MPa",
    "pre_strain": "choice: the isometric installation stretch that gives the datasheet's pull",
    "installation_temperature_K": "choice: installed at the ambient",
    "rated_stress_Pa": "[D] recommended maximum pull for long life (143 g at 0.100 mm)",
})
FILE_HEADER = (
    "# A wire for smamuscle (smamuscle.physics.wire.WireParams): every constant with its unit and source.",
    "# Use it with --set wire=PATH. A field left out keeps the built-in Flexinol 0.100 mm LT value.",
    "# [D] Dynalloy, Technical Characteristics of Flexinol Actuator Wires (F1140); [S] Shaw, Churchill &",
    "# Iadicola 2008; [CC] Churchill & Chu 1975; [EA] Elahinia & Ahmadian 2005; [B] Brinson 1993;",
    "# [ML] Flexinol isobaric loops at 50-200 MPa, github.com/maestrolab/calibrating (shape only).",
    "# Details: docs/physics.md §3.",
)


@dataclass(frozen=True, eq=False)
class WireParams:
    """Parameters of one SMA wire and its installation (frozen, validated); by default
    Flexinol 0.100 mm LT, the wire of ``wires/flexinol_100_lt.toml``.

    ``eq=False``: parameters compare (and hash) by identity, since fields may be arrays.
    Sources in docs/physics.md §3 ([D] Dynalloy F1140, [S] Shaw, Churchill & Iadicola 2008).

    Description (not physics: not in :meth:`as_dict`, the calibration key)
        name, description : the wire's, as in its file. sources : field name → where its
            value comes from (:data:`DEFAULT_SOURCES`); :meth:`replace` drops the source of
            a value it changes.

    Thermal (eq T)
        density_kg_m3 : 6450 [D].
        specific_heat_J_kgK : 450, DSC of NiTi wire [S] (Dulong–Petit gives 468; the
            datasheet's 0.2 cal/g·°C = 837 is 1.8× the measured value).
        latent_heat_J_kg : 19.7 kJ/kg, DSC of shape-memory wire [S] (datasheet 24.2).
        resistivity_martensite_ohm_m, resistivity_austenite_ohm_m : 80 / 100 µΩ·cm [D];
            the austenite value gives 127 Ω/m at 0.100 mm (datasheet 126 Ω/m).
        convection_W_m2K : None (the default): natural convection from a horizontal cylinder
            of the wire's diameter in still air at the wire's own temperature, Churchill & Chu
            (1975) [CC] with the air's k and ν at the film temperature (linear fits to
            Incropera & DeWitt's Table A.4, Pr 0.70; :func:`smamuscle.physics.sma.convection_W_m2K`):
            h = 93 W/(m²·K) at ΔT → 0, 134 at 20 K, 145 at 50 K, 158 at 100 K above ambient.
            A number is a constant h (W/(m²·K)), as older wire files give (145 was Churchill–Chu
            at 40–60 K). Radiation is left out: εσ(T⁴ − T_amb⁴) at 90 °C is 567ε W/m²
            against h ΔT = 10.6 kW/m², at most 5 % (ε = 1). τ = ρ c d / (4 h(T)) is 0.46 s
            at the rated current's steady state (122 °C), 0.78 s near ambient.
        ambient_temperature_K : 20 °C. rated_current_A : 0.200 A, "~1 s contraction" [D].
    Phase (eq P)
        austenite_start_K ... martensite_finish_K : the LT temperatures [D], measured
            at ``transformation_stress_Pa`` = 172 MPa; at a stress σ a temperature X is
            X + (σ − 172 MPa) / C (:meth:`zero_stress_temperatures_K`).
        clausius_austenite_Pa_K, clausius_martensite_Pa_K : C_A = C_M = 10.3 MPa/K
            (Elahinia & Ahmadian 2005, for Flexinol; literature 6–14). C_A may exceed C_M
            as long as every class's bands stay apart up to twice ``rated_stress_Pa``.
        transition_spread_low_K, transition_spread_high_K, width_spread_K : 2, 2, 4 K,
            the spreads of the transformation classes (:meth:`class_offsets_K`): the
            temperatures of the wire's grains scatter below (2 K) and above (2 K) the
            bands above, which gives the major loop its tails (measured Flexinol loops
            have long tails; wider ones here slow the datasheet's relaxation past 20 %);
            their hysteresis widths scatter by 4 K, which rounds inner loops. All zero,
            and no growth: one class, the plain cosine bands.
        transition_spread_low_growth_K_Pa, transition_spread_high_growth_K_Pa : 0, 0 K/Pa
            (one stress in the datasheet): how fast the two spreads grow with the stress
            σ⁺ (``class_offsets_K(σ⁺)``), ≥ 0. Each class keeps its hysteresis width; the
            tails lengthen, as measured Flexinol loops' lower tails do (`smamuscle wire
            fit` fits both).
    Orientation (eq D)
        detwinning_start_Pa, detwinning_finish_Pa : σ_s = 20, σ_f = 70 MPa. Dynalloy's
            cooling (reset) force is "based on ~70 MPa", so the stroke is complete there;
            the ~30 MPa "deformation force" quoted for cold wire (one sixth of the pull)
            already stretches it, so orientation starts below.
        max_recoverable_strain : ε_L = 0.04, the stroke of fully oriented martensite
            (3–5 % for long life [D]; 0.067 at most).
    Constitutive (eq C)
        modulus_austenite_Pa, modulus_martensite_Pa : E_A = 75 GPa, E_M = 28 GPa
            (Elahinia & Ahmadian 2005; vendors give 75–83 / 28–41).
        thermal_expansion_austenite_per_K, thermal_expansion_martensite_per_K : 11.0e-6 /
            6.6e-6 [D]; the thermoelastic coefficient is Θ = −E α (−0.83 MPa/K hot).
        installation_temperature_K : T_0, the temperature the wire was installed (and its
            pre-strain set) at, the reference of its thermal strain; None: the ambient. A
            change of ambient after installation keeps it (the plant's ``ambient_step_C``).
        pre_strain : strain of the wire at the scene's rest length, relative to its
            stress-free austenite length: how far it was stretched when installed
            taut, cold. 0.35 % gives the isometric rig the datasheet's pull (eq C hot:
            E_A (0.35 % − α ΔT)); trained there, the cold wire sits at 13 MPa, 7.6 %
            oriented (:func:`smamuscle.physics.sma.trained_detwinned_fraction`). In
            the loaded rigs the bias sets it (:func:`smamuscle.physics.sma.cold_strain_for_stress`).
    Limits
        rated_stress_Pa : 172 MPa, the datasheet's recommended maximum pull for long life
            [D]; runs above it warn (docs/physics.md §6).
    Geometry
        diameter_m : 0.100 mm. length_m : 0.10 m (per-unit arrays allowed).
    """

    diameter_m: float | np.ndarray = 100e-6
    length_m: float | np.ndarray = 0.10
    density_kg_m3: float = 6450.0
    specific_heat_J_kgK: float = 450.0
    latent_heat_J_kg: float = 19.7e3
    resistivity_martensite_ohm_m: float = 80e-8
    resistivity_austenite_ohm_m: float = 100e-8
    convection_W_m2K: float | None = None
    ambient_temperature_K: float = ZERO_CELSIUS_K + 20.0
    rated_current_A: float = 0.200
    austenite_start_K: float | np.ndarray = ZERO_CELSIUS_K + 68.0
    austenite_finish_K: float | np.ndarray = ZERO_CELSIUS_K + 78.0
    martensite_start_K: float | np.ndarray = ZERO_CELSIUS_K + 52.0
    martensite_finish_K: float | np.ndarray = ZERO_CELSIUS_K + 42.0
    transformation_stress_Pa: float = 172e6
    clausius_austenite_Pa_K: float = 10.3e6
    clausius_martensite_Pa_K: float = 10.3e6
    transition_spread_low_K: float = 2.0
    transition_spread_high_K: float = 2.0
    transition_spread_low_growth_K_Pa: float = 0.0
    transition_spread_high_growth_K_Pa: float = 0.0
    width_spread_K: float = 4.0
    modulus_austenite_Pa: float = 75e9
    modulus_martensite_Pa: float = 28e9
    thermal_expansion_austenite_per_K: float = 11.0e-6
    thermal_expansion_martensite_per_K: float = 6.6e-6
    max_recoverable_strain: float = 0.04
    detwinning_start_Pa: float = 20e6
    detwinning_finish_Pa: float = 70e6
    pre_strain: float = 0.0035
    installation_temperature_K: float | None = None
    rated_stress_Pa: float = 172e6
    name: str = "Flexinol 0.100 mm LT"
    description: str = ("Dynalloy Flexinol 0.100 mm (0.004 in) LT (70 °C) NiTi actuator wire in still air, "
                        "from its datasheet and measured NiTi values")
    sources: Mapping[str, str] = field(default_factory=lambda: DEFAULT_SOURCES)

    def __post_init__(self) -> None:
        self._check_description()
        for f in dataclasses.fields(self):
            if f.name in DESCRIPTION_FIELDS:
                continue
            value = getattr(self, f.name)
            if value is None and f.name in WORDS:
                continue
            if f.name in PER_UNIT_FIELDS and np.ndim(value) > 0:
                value = np.array(value, dtype=np.float64)      # private, read-only copy
                value.flags.writeable = False
            elif np.ndim(value) == 0:
                value = float(value)
            else:
                raise ValueError(f"WireParams.{f.name} must be a scalar (only {', '.join(PER_UNIT_FIELDS)}"
                                 f" may vary per unit); got an array of shape {np.shape(value)}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"WireParams.{f.name} must be finite; got {value!r}")
            object.__setattr__(self, f.name, value)
        try:
            np.broadcast_shapes(*(np.shape(getattr(self, n)) for n in PER_UNIT_FIELDS))
        except ValueError:
            raise ValueError("WireParams per-unit fields must broadcast to one (n_runs, n_units) shape; "
                             f"got shapes { {n: np.shape(getattr(self, n)) for n in PER_UNIT_FIELDS} }") from None
        positive = ("diameter_m", "length_m", "density_kg_m3", "specific_heat_J_kgK",
                    "resistivity_martensite_ohm_m", "resistivity_austenite_ohm_m", "convection_W_m2K",
                    "ambient_temperature_K", "clausius_austenite_Pa_K", "clausius_martensite_Pa_K",
                    "modulus_austenite_Pa", "modulus_martensite_Pa", "max_recoverable_strain")
        for name in positive:
            if getattr(self, name) is None:
                continue
            if not np.all(np.asarray(getattr(self, name)) > 0):
                raise ValueError(f"WireParams.{name} must be > 0 (SI units, kelvin); got {getattr(self, name)!r}")
        for name in ("latent_heat_J_kg", "rated_current_A", "transformation_stress_Pa", "detwinning_start_Pa",
                     "transition_spread_low_K", "transition_spread_high_K", "width_spread_K", "rated_stress_Pa",
                     "transition_spread_low_growth_K_Pa", "transition_spread_high_growth_K_Pa",
                     "thermal_expansion_austenite_per_K", "thermal_expansion_martensite_per_K"):
            if getattr(self, name) < 0:
                raise ValueError(f"WireParams.{name} must be >= 0; got {getattr(self, name)!r}")
        if self.max_recoverable_strain > 0.08:
            raise ValueError(f"WireParams.max_recoverable_strain ({self.max_recoverable_strain}) is beyond what "
                             "NiTi recovers (~0.067 at most, 0.03-0.05 for long life): lower max_recoverable_strain")
        if not self.detwinning_finish_Pa > self.detwinning_start_Pa:
            raise ValueError(f"WireParams: detwinning_finish_Pa ({self.detwinning_finish_Pa:g}) must exceed "
                             f"detwinning_start_Pa ({self.detwinning_start_Pa:g}); orientation needs a stress band")
        a_s, a_f, m_s, m_f = (np.asarray(t) for t in self.zero_stress_temperatures_K())
        if not (np.all(m_f < m_s) and np.all(m_s < a_s) and np.all(a_s < a_f)):
            raise ValueError("WireParams transformation temperatures (martensite_finish_K, martensite_start_K, "
                             "austenite_start_K, austenite_finish_K) must satisfy M_f < M_s < A_s < A_f for "
                             "every unit, also at zero stress (kelvin); check the values, C_A/C_M, or lower "
                             "temperature_sd_K")
        gap = np.minimum(self.narrowest_gap_K(0.0), self.narrowest_gap_K(2.0 * self.rated_stress_Pa))
        if np.any(gap <= 0):
            raise ValueError(f"WireParams: the narrowest transformation class's bands overlap (M_s > A_s by "
                             f"{-np.min(gap):.3g} K) between zero and twice the rated stress "
                             f"({2e-6 * self.rated_stress_Pa:g} MPa); "
                             "widen A_s - M_s, lower width_spread_K, or bring C_A and C_M (clausius_*) closer")
        slowest = min(1.0 / self.clausius_austenite_Pa_K, 1.0 / self.clausius_martensite_Pa_K)
        if not slowest + np.min(self.class_offset_slopes_K_Pa()) > 0:          # every class's T rises with σ
            raise ValueError("WireParams: transition_spread_low_growth_K_Pa "
                             f"({1e6 * self.transition_spread_low_growth_K_Pa:g} K/MPa) would lower the first classes' "
                             "transformation temperatures as the stress rises; keep it below "
                             f"{1e6 * slowest / abs(Z_CENTRE.min()):.3g} K/MPa (1/C over the lowest class's "
                             "quantile)")
        if np.any(a_s <= self.ambient_temperature_K - 50.0):
            raise ValueError("WireParams: the zero-stress A_s is implausibly low; transformation temperatures "
                             "are in kelvin (add 273.15 to °C values)")

    def _check_description(self) -> None:
        if not (isinstance(self.name, str) and self.name.strip() and isinstance(self.description, str)):
            raise ValueError(f"WireParams: name must be a non-empty string and description a string; got "
                             f"{self.name!r}, {self.description!r}")
        if not isinstance(self.sources, Mapping) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in self.sources.items()):
            raise ValueError("WireParams.sources must map field names to strings")
        unknown = sorted(set(self.sources) - set(FILE_FIELDS))
        if unknown:
            raise ValueError(f"WireParams.sources: {unknown[0]!r} is not a field; fields are {', '.join(FILE_FIELDS)}")
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))

    @property
    def reference_temperature_K(self) -> float:
        """T_0 of the thermal strain (eq C): the installation temperature, by default the ambient."""
        return self.ambient_temperature_K if self.installation_temperature_K is None else \
            self.installation_temperature_K

    # --- derived geometry -------------------------------------------------------------
    @property
    def area_m2(self) -> float | np.ndarray:
        """Cross-section π d² / 4."""
        return np.pi / 4.0 * self.diameter_m ** 2

    @property
    def thermal_time_constant_s(self) -> float | np.ndarray:
        """τ = ρ c d / (4 h), the thermal time constant without latent heat (docs/physics.md §2).

        With h(T) (``convection_W_m2K`` None) h at the steady state of ``rated_current_A`` in
        austenite (0.46 s at 122 °C for the defaults); at any temperature:
        :func:`smamuscle.physics.sma.thermal_time_constant_s`."""
        if self.convection_W_m2K is None:
            from . import sma
            tau = sma.thermal_time_constant_s(self, sma.steady_state_temperature_K(self, self.rated_current_A, 0.0))
            return float(tau) if np.ndim(tau) == 0 else tau
        return self.density_kg_m3 * self.specific_heat_J_kgK * self.diameter_m / (4.0 * self.convection_W_m2K)

    def zero_stress_temperatures_K(self) -> tuple:
        """(A_s, A_f, M_s, M_f) at zero stress: datasheet values − transformation_stress_Pa / C."""
        da = self.transformation_stress_Pa / self.clausius_austenite_Pa_K
        dm = self.transformation_stress_Pa / self.clausius_martensite_Pa_K
        return (self.austenite_start_K - da, self.austenite_finish_K - da,
                self.martensite_start_K - dm, self.martensite_finish_K - dm)

    def class_offsets_K(self, stress_Pa: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(heating, cooling) offsets of the transformation classes of eq P at the stress σ⁺
        ``stress_Pa``, K, each of shape (K,): class k's A band is [A_s, A_f] + heating[k],
        its M band [M_f, M_s] + cooling[k]; :meth:`class_offset_slopes_K_Pa` their rate in σ⁺.

        The classes are a Preisach-type discretisation of a two-dimensional distribution
        of hysterons (docs/physics.md §2): a centre shift c (both bands move together; a
        two-piece normal with spreads ``transition_spread_low_K`` below its median and
        ``transition_spread_high_K`` above, each grown by its growth × σ⁺) and a width
        shift d (the A band moves up by d/2, the M band down by d/2; normal, ``width_spread_K``). The K = 8 classes take
        equal shares at the points of a rank-1 lattice of the unit square, (u, v) =
        ((k + ½)/8, ((3k mod 8) + ½)/8), mapped through the quantile functions. With no
        spread (and no growth) there is one class, the band of the fields themselves."""
        if not self._has_classes():
            return np.zeros(1), np.zeros(1)
        centre = np.where(Z_CENTRE < 0, self.transition_spread_low_K, self.transition_spread_high_K) * Z_CENTRE
        if stress_Pa > 0:
            centre = centre + stress_Pa * self.class_offset_slopes_K_Pa()
        width = self.width_spread_K * Z_WIDTH
        return centre + 0.5 * width, centre - 0.5 * width

    def class_offset_slopes_K_Pa(self) -> np.ndarray:
        """d offset_k / dσ⁺ of every class, K/Pa, the same for both bands (the spreads' growth)."""
        if not self._has_classes():
            return np.zeros(1)
        return np.where(Z_CENTRE < 0, self.transition_spread_low_growth_K_Pa,
                        self.transition_spread_high_growth_K_Pa) * Z_CENTRE

    def _has_classes(self) -> bool:
        return bool(self.transition_spread_low_K or self.transition_spread_high_K or self.width_spread_K
                    or self.transition_spread_low_growth_K_Pa or self.transition_spread_high_growth_K_Pa)

    def narrowest_gap_K(self, stress_Pa: float = 0.0):
        """min over classes of A_s − M_s at ``stress_Pa`` (per unit): > 0 keeps every class's
        bands apart (eq P)."""
        a_s, _, m_s, _ = (np.asarray(t) for t in self.zero_stress_temperatures_K())
        heating, cooling = self.class_offsets_K()
        shift = stress_Pa * (1.0 / self.clausius_austenite_Pa_K - 1.0 / self.clausius_martensite_Pa_K)
        return a_s - m_s + np.min(heating - cooling) + shift

    def as_dict(self) -> dict:
        """Every physical field by name (per-unit arrays as nested lists): a stable, readable key
        (the calibration's). Name, description and sources do not enter it."""
        return {name: np.asarray(getattr(self, name)).tolist() for name in FILE_FIELDS}

    def replace(self, **changes) -> WireParams:
        """A validated copy with some fields changed; a changed value loses its source unless
        ``sources`` is given too."""
        if "sources" not in changes:
            changes["sources"] = {k: v for k, v in self.sources.items()
                                  if k not in changes or _same(changes[k], getattr(self, k))}
        return dataclasses.replace(self, **changes)

    # --- the wire file -----------------------------------------------------------------
    def document(self) -> dict:
        """The wire file's content, JSON-ready: ``name``, ``description`` and, per field, its
        ``{"value", "unit", "source"}`` in the file's units (``value`` ``"ambient"`` for an
        installation temperature that is not set)."""
        entries = {key: {"value": value if isinstance(value, str) else float(value), "unit": unit, "source": source}
                   for key, value, unit, source in self._entries()}
        return {"name": self.name, "description": self.description, **entries}

    def to_toml(self) -> str:
        """The wire file: one line per field, in the units of :data:`FILE_FIELDS`, with its source.
        :meth:`from_toml` reads it back bit for bit. Per-unit arrays are refused: a file
        describes the nominal wire (the spread is :class:`Variability`)."""
        entries = [(key, _toml_string(value) if isinstance(value, str) else _toml_number(value), unit, source)
                   for key, value, unit, source in self._entries()]
        key_width, value_width = (max(len(e[i]) for e in entries) for i in (0, 1))
        lines, group = [*FILE_HEADER, f"name = {_toml_string(self.name)}",
                        f"description = {_toml_string(self.description)}"], None
        for (key, value, unit, source), spec in zip(entries, FILE_FIELDS.values()):
            if spec.group != group:
                lines += ["", f"# {spec.group}"]
                group = spec.group
            lines.append(f"{key:<{key_width}} = {{ value = {value + ',':<{value_width + 1}} unit = "
                         f"{_toml_string(unit) + ',':<11} source = {_toml_string(source)} }}")
        return "\n".join(lines) + "\n"

    def write_toml(self, path) -> None:
        """:meth:`to_toml` written to ``path`` atomically."""
        from ..files import replace_atomically
        text = self.to_toml()
        replace_atomically(Path(path), lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))

    @classmethod
    def from_toml(cls, path) -> WireParams:
        """The wire of the file at ``path``. A field the file leaves out keeps the default
        (Flexinol 0.100 mm LT) value and source, so a partial file changes a few fields; a
        name left out is the file's stem. Anything wrong is a ValueError naming the file, the
        line and the fix."""
        path = Path(path)
        text, raw = _read_toml(path)
        problem = _Problems(path, text)
        unknown = [key for key in raw if key not in ("name", "description") and key not in BY_KEY]
        if unknown:
            close = difflib.get_close_matches(unknown[0], [*BY_KEY, "name", "description"], n=2, cutoff=0.6)
            hint = f"did you mean {' or '.join(close)}?" if close else \
                f"a wire file has name, description and {', '.join(BY_KEY)}"
            raise problem.at(unknown[0], f"unknown key {unknown[0]!r}; {hint}")
        for key in ("name", "description"):
            if key in raw and not isinstance(raw[key], str):
                raise problem.at(key, f'{key} must be a string in quotes, e.g. {key} = "my wire"')
        values: dict[str, Any] = {}
        sources = dict(DEFAULT_SOURCES)
        for key, entry in raw.items():
            if key in BY_KEY:
                name = BY_KEY[key]
                values[name], sources[name] = _field_from_file(FILE_FIELDS[name], entry, problem.bound(key))
        try:
            return cls(**values, name=raw.get("name", path.stem), description=raw.get("description", ""),
                       sources=sources)
        except ValueError as bad:                     # WireParams' own checks name SI fields
            keys = [FILE_FIELDS[name].key for name in FILE_FIELDS if re.search(rf"\b{name}\b", str(bad))]
            shown = f" (in the file: {', '.join(keys)})" if keys else ""
            raise problem.at(next((k for k in keys if k in raw), None), f"{bad}{shown}") from None

    def _entries(self):
        """(file key, value in the file's unit as a Decimal or "ambient", unit, source) per field."""
        if any(np.ndim(getattr(self, name)) for name in PER_UNIT_FIELDS):
            raise ValueError("WireParams with per-unit arrays cannot be written to a wire file: the file describes "
                             "the nominal wire (the spread is Variability); write the nominal WireParams")
        for name, spec in FILE_FIELDS.items():
            value = getattr(self, name)
            yield (spec.key, WORDS[name] if value is None else spec.from_si(value), spec.unit,
                   self.sources.get(name, ""))

    def with_variability(self, rng: np.random.Generator, shape: tuple[int, ...],
                         variability: Variability) -> WireParams:
        """A copy whose per-unit fields are arrays of ``shape`` drawn from ``rng``.

        Diameter and length are log-normal around the nominal value (median nominal,
        always positive): ``x = x0 · exp(cv · z)``. The four transformation temperatures
        of a unit move together by ``temperature_sd_K · z`` (composition and heat
        treatment shift the whole hysteresis loop; band widths are kept).

        Draws, in this fixed order, three ``standard_normal(shape)`` arrays (diameter,
        length, temperature) whatever the spreads, so a zero spread gives exactly the
        nominal values and does not change which numbers later draws see.
        """
        return self.varied(variability, *variability.normals(rng, shape))

    def varied(self, variability: Variability, z_diameter, z_length, z_temperature) -> WireParams:
        """A copy whose per-unit fields move by the standard normal arrays ``z_*`` as in
        :meth:`with_variability` (which draws them; many runs' draws, stacked, make one copy)."""
        shift = variability.temperature_sd_K * z_temperature
        return self.replace(
            diameter_m=self.diameter_m * np.exp(variability.diameter_cv * z_diameter),
            length_m=self.length_m * np.exp(variability.length_cv * z_length),
            austenite_start_K=self.austenite_start_K + shift,
            austenite_finish_K=self.austenite_finish_K + shift,
            martensite_start_K=self.martensite_start_K + shift,
            martensite_finish_K=self.martensite_finish_K + shift,
        )


assert [f.name for f in dataclasses.fields(WireParams) if f.name not in DESCRIPTION_FIELDS] == list(FILE_FIELDS), \
    "every physical WireParams field needs its key and unit in FILE_FIELDS, in the class's order"


def _same(new, old) -> bool:
    """Whether a replaced value equals the old one (so its source still holds)."""
    return new is old or (new is not None and old is not None and np.ndim(new) == 0 and np.ndim(old) == 0
                          and float(new) == float(old))


def _toml_number(number: Decimal) -> str:
    """A TOML float that reads back as exactly ``number``: plain, or with an exponent when long."""
    number = number.normalize(_EXACT)
    text = format(number, "f") if -7 < number.adjusted() < 16 else format(number, "e")
    return text if "." in text or "e" in text else text + ".0"


def _toml_string(text: str) -> str:
    """A TOML basic string (JSON's escapes are TOML's)."""
    return json.dumps(text, ensure_ascii=False)


def _read_toml(path: Path) -> tuple[str, dict]:
    """The text of a TOML file and its table, numbers as exact Decimals."""
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as problem:
        raise ValueError(f"cannot read the wire file {path}: {problem.strerror or problem}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file; a wire file is UTF-8 TOML") from None
    try:
        return text, tomllib.loads(text, parse_float=Decimal)
    except tomllib.TOMLDecodeError as problem:
        at = re.search(r"\(at line (\d+), column \d+\)", str(problem))
        raise ValueError(f"{path}:{at.group(1) if at else 1}: not a valid TOML file: {problem}") from None


class _Problems:
    """Errors that name the wire file and the line of a key (tomllib gives no lines)."""

    def __init__(self, path: Path, text: str):
        self.path, self.lines = path, text.splitlines()

    def at(self, key: str | None, message: str) -> ValueError:
        pattern = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=") if key else None
        line = next((n for n, text in enumerate(self.lines, start=1) if pattern and pattern.match(text)), 1)
        return ValueError(f"{self.path}:{line}: {message}")

    def bound(self, key: str):
        return lambda message: self.at(key, message)


#: what a word in a wire file means, for its error message
WORD_MEANING = {AMBIENT: "installed at the ambient", CHURCHILL_CHU: "natural convection at the wire's temperature"}


def _field_from_file(spec: FileField, entry, error) -> tuple[float | None, str]:
    """(SI value, source) of one line of a wire file; ``error(message)`` names its line."""
    form = f'{spec.key} = {{ value = ..., unit = "{spec.unit}", source = "..." }}'
    if not isinstance(entry, dict) or not {"value", "unit"} <= set(entry) or set(entry) - {"value", "unit", "source"}:
        raise error(f"write {spec.key} as {form} (source optional)")
    if entry["unit"] != spec.unit:
        raise error(f"{spec.key} is in {spec.unit}, not {entry['unit']!r}: give its value in {spec.unit} "
                    f'(unit = "{spec.unit}")')
    source, value = entry.get("source", ""), entry["value"]
    if not isinstance(source, str):
        raise error(f"{spec.key}: source must be a string in quotes")
    word = WORDS.get(BY_KEY[spec.key])
    if word is not None and value == word:
        return None, source
    if isinstance(value, bool) or not isinstance(value, (int, Decimal)):
        also = f' (or "{word}": {WORD_MEANING[word]})' if word else ""
        raise error(f"{spec.key}: value must be a number in {spec.unit}{also}, got {value!r}")
    return spec.to_si(value), source


#: the wires that ship with the package, by name (``--set wire=NAME``); the first is the default
WIRES_DIR = Path(__file__).parent / "wires"
BUILT_IN_WIRES = {"flexinol-100-lt": WIRES_DIR / "flexinol_100_lt.toml"}
DEFAULT_WIRE = next(iter(BUILT_IN_WIRES))


#: the setting that chooses the wire (`--set wire=...`: every sma-* scenario, calibrate, datasheet, wire test)
WIRE_PARAMETER = Param("wire", str, DEFAULT_WIRE, "the wire: a built-in one (flexinol-100-lt: Flexinol 0.100 mm "
                       "LT) or the path of a wire file (.toml, relative to the working directory; docs/physics.md, "
                       "wire files)")


def load_wire(reference: str) -> WireParams:
    """A built-in wire by name (:data:`BUILT_IN_WIRES`) or a wire file by path (relative to
    the working directory); a bad one is a ValueError naming the file and the fix."""
    path = BUILT_IN_WIRES.get(reference) or Path(reference).expanduser()
    if reference not in BUILT_IN_WIRES and not path.is_file():
        raise ValueError(f"wire {reference!r}: no such file; give the path of a wire file (.toml) or a built-in "
                         f"wire: {', '.join(BUILT_IN_WIRES)}")
    return WireParams.from_toml(path)


@dataclass(frozen=True)
class Variability:
    """Per-unit manufacturing spread, drawn from each run's seed (:meth:`WireParams.with_variability`).

    ``diameter_cv`` 1.5 %: drawn NiTi wire is specified to about ±2-3 % of diameter
    (read as a ±2σ band). ``temperature_sd_K`` 2 K: transformation temperatures scatter a
    few kelvin between lots (Dynalloy quotes them to about ±5 °C). ``length_cv`` 0.02 %:
    a unit's wire of length ℓ_i mounted between anchors L_rest apart carries the strain
    pre_strain + (L − ℓ_i)/ℓ_i, so its spread is a spread of pre-strain; wires tensioned on
    a jig before crimping land within about ±0.02 mm of 100 mm (±6 % of the 0.35 %
    pre-strain, 1σ), while cut-to-length wires (±0.5 mm) would leave some units slack and
    others far over the datasheet pull.
    """

    diameter_cv: float = 0.015
    length_cv: float = 0.0002
    temperature_sd_K: float = 2.0

    def __post_init__(self):
        for name in ("diameter_cv", "length_cv", "temperature_sd_K"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"Variability.{name} must be a finite number >= 0, got {value!r}")

    @staticmethod
    def normals(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """The draws of :meth:`WireParams.with_variability`: three ``standard_normal(shape)``
        arrays (diameter, length, temperature), stacked, shape (3,) + shape."""
        return np.stack([rng.standard_normal(tuple(shape)) for _ in range(3)])

    @classmethod
    def none(cls) -> Variability:
        return cls(0.0, 0.0, 0.0)
