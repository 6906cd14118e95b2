"""The heater drive: an ideal current source (``drive = "current"``, the default, today's
behaviour bit for bit) or PWM from a fixed supply voltage (``"voltage"``), where a wire
takes at most V/R(ξ, ε), its resistance at the start of each physics step, checked
against resistances and temperatures derived by hand."""
import json

import numpy as np
import pytest

from smamuscle import catalog, markov
from smamuscle.cli import main
from smamuscle.physics import calibrate, sma
from smamuscle.physics.faults import FaultSchedule
from smamuscle.physics.plant import DRIVES, PhysicsPlant, Rig
from smamuscle.physics.rigs import rig, rig_parameters
from smamuscle.physics.wire import ZERO_CELSIUS_K, Variability, WireParams
from smamuscle.plant import run_seeds

pytestmark = pytest.mark.physics

EXACT = Variability(0.0, 0.0, 0.0)
#: the default wire, its convection pinned so that the hand-derived temperatures hold
WIRE = WireParams().replace(convection_W_m2K=145.0)
AREA = np.pi / 4 * 100e-6 ** 2                   # A = π d²/4 of the 0.100 mm wire, m²
R_COLD = 80e-8 * 0.10 / AREA                     # ρ_M ℓ/A = 10.19 Ω (100 mm, martensite)
R_HOT = 100e-8 * 0.10 / AREA                     # ρ_A ℓ/A = 12.73 Ω (austenite)
STRETCH = (1 + 0.0035) ** 2                      # (1 + ε)² at the isometric pre-strain
LOSS = 145.0 * np.pi * 100e-6                    # h π d, W/(m·K)


def test_the_resistance_of_a_wire_by_hand():
    np.testing.assert_allclose([R_COLD, R_HOT], [10.186, 12.732], atol=1e-3)
    assert sma.wire_resistance_ohm(WIRE, 1.0, 0.0) == pytest.approx(R_COLD, rel=1e-12)
    assert sma.wire_resistance_ohm(WIRE, 0.0, 0.0) == pytest.approx(R_HOT, rel=1e-12)
    assert sma.wire_resistance_ohm(WIRE, 0.0, 0.0) / sma.wire_resistance_ohm(WIRE, 1.0, 0.0) == pytest.approx(1.25)
    # constant volume: stretched 4 %, the wire is 4 % longer and 4 % thinner
    np.testing.assert_allclose(sma.wire_resistance_ohm(WIRE, np.array([1.0, 0.5, 0.0]), 0.04),
                               np.array([R_COLD, (R_COLD + R_HOT) / 2, R_HOT]) * 1.04 ** 2, rtol=1e-12)


def _plant(n_units=4, **rig_settings):
    settings = {"control_period_s": 0.5, "physics_step_s": 0.002, "variability": EXACT, "wire": WIRE,
                **rig_settings}
    return PhysicsPlant(agent_model=markov.two_state(), n_units=n_units, rig=Rig(**settings), n_threads=1,
                        faults=FaultSchedule(stuck_on_fraction=1.0))


class _Spy:
    """Every call of ``sma.driver_current_A`` in the plant: its limit, ξ and the current it gave."""

    def __init__(self, monkeypatch):
        self.limits, self.xi, self.currents = [], [], []
        real = sma.driver_current_A

        def spy(params, temperature_K, martensite_fraction, hold_K, max_current_A, response_s, dt_s):
            current = real(params, temperature_K, martensite_fraction, hold_K, max_current_A, response_s, dt_s)
            self.limits.append(np.array(max_current_A, dtype=float))
            self.xi.append(np.array(martensite_fraction))
            self.currents.append(np.array(current))
            return current
        monkeypatch.setattr(sma, "driver_current_A", spy)


def _heat(plant, periods):
    """All heaters stuck on for ``periods`` control periods."""
    plant.reset(run_seeds(0, [0]))
    for _ in range(periods):
        plant.advance(np.array([[0.0, 0.0]]))
    return plant


def test_the_default_drive_is_the_current_source_bit_for_bit(monkeypatch):
    """The driver gets exactly heater_current_A where heated and no resistance is computed;
    the supply voltage does not matter. (The golden traces, test_golden.py, pin the numbers.)"""
    assert Rig().drive == "current" and DRIVES == ("current", "voltage")
    assert rig("isometric", rig_parameters("isometric")).drive == "current"
    spy = _Spy(monkeypatch)
    monkeypatch.setattr(sma, "wire_resistance_ohm", lambda *a: pytest.fail("a current drive needs no resistance"))
    plant = _plant(heater_current_A=0.17, hold_temperature_C=500.0)
    default = _heat(plant, 2)
    assert all(np.array_equal(limit, np.full((1, 4), 0.17)) for limit in spy.limits)
    assert len(spy.limits) == 2 * plant.n_sub
    other = _heat(_plant(heater_current_A=0.17, hold_temperature_C=500.0, supply_voltage_V=7.0), 2)
    assert np.array_equal(default.sma_state.temperature_K, other.sma_state.temperature_K)
    assert np.array_equal(default.tension_N, other.tension_N)
    assert np.array_equal(default.wear()["joule_energy_J"], other.wear()["joule_energy_J"])


def test_a_voltage_drive_gives_v_over_r_cold_then_v_over_r_hot_as_the_wire_transforms(monkeypatch):
    """A hold never reached (500 °C): the driver takes all the supply gives, V/R(ξ, ε) at
    each step's start. Cold martensite at first, V/R_cold; then, as the wire turns to
    austenite, its resistance rises 25 % and its current falls to V/R_hot, never rising."""
    spy, volts = _Spy(monkeypatch), 2.5
    plant = _heat(_plant(drive="voltage", supply_voltage_V=volts, hold_temperature_C=500.0), 12)
    currents = np.array([c[0, 0] for c in spy.currents])
    assert spy.xi[0][0, 0] == 1.0 and plant.sma_state.martensite_fraction.max() == 0.0
    assert currents[0] == pytest.approx(volts / (R_COLD * STRETCH), rel=1e-12)          # 0.244 A
    assert currents[-1] == pytest.approx(volts / (R_HOT * STRETCH), rel=1e-12)          # 0.195 A
    assert currents[-1] / currents[0] == pytest.approx(0.8, rel=1e-12)
    assert np.all(np.diff(currents) <= 1e-15)
    falling = np.flatnonzero(np.diff(currents) < 0)
    assert falling[0] > 0 and falling[-1] < len(currents) - 2                    # while it transforms only
    for limit, xi, current in zip(spy.limits, spy.xi, spy.currents):             # always at the limit
        np.testing.assert_allclose(current, limit, rtol=1e-12)
        np.testing.assert_allclose(limit, volts / sma.wire_resistance_ohm(WIRE, xi, WIRE.pre_strain), rtol=1e-12)
    # the meter: I² R(ξ) dt with the current applied (R of the thermal model, ρ_e(ξ) ℓ/A)
    joule = sum(float(np.sum(c ** 2 * sma.wire_resistance_ohm(WIRE, xi, 0.0))) for c, xi in
                zip(spy.currents, spy.xi)) * plant.rig.physics_step_s
    assert plant.wear()["joule_energy_J"][0] == pytest.approx(joule, rel=1e-9)


def test_a_voltage_drive_holds_the_hold_temperature_when_the_voltage_is_enough(monkeypatch):
    """2.5 V gives a hot wire 0.195 A, more than the 0.158 A that holds 90 °C in still air
    (√(h π d ΔT A/ρ_A)): the driver holds it exactly, below full duty."""
    spy = _Spy(monkeypatch)
    plant = _heat(_plant(drive="voltage", supply_voltage_V=2.5), 12)
    hold = 90.0 + ZERO_CELSIUS_K
    np.testing.assert_allclose(plant.sma_state.temperature_K, hold, atol=1e-6)
    holding = np.sqrt(LOSS * (hold - WIRE.ambient_temperature_K) * AREA / 100e-8)
    assert holding == pytest.approx(0.158, abs=1e-3)
    np.testing.assert_allclose(spy.currents[-1], holding, rtol=1e-6)
    assert np.all(spy.currents[-1] < 0.9 * spy.limits[-1])                          # duty (I/I_max)² < 0.81


@pytest.mark.parametrize("volts, martensite", [(2.0, 0.0), (1.0, 1.0)])
def test_a_voltage_too_low_for_the_hold_settles_where_joule_heat_meets_the_loss(volts, martensite):
    """At full duty the wire settles at T_amb + (V/R)² ρ_e/(A h π d) with R = ρ_e ℓ (1+ε)²/A:
    2.0 V turns it to austenite but stops at 88.0 °C, short of the 90 °C hold (holding it
    takes 2.03 V); 1.0 V leaves it martensite at 41.3 °C."""
    plant = _heat(_plant(drive="voltage", supply_voltage_V=volts), 20)               # 10 s = 20 τ
    resistivity = 80e-8 if martensite else 100e-8
    current = volts / (resistivity * 0.10 * STRETCH / AREA)
    settled = WIRE.ambient_temperature_K + current ** 2 * resistivity / AREA / LOSS
    assert settled - ZERO_CELSIUS_K == pytest.approx(88.0 if martensite == 0.0 else 41.3, abs=0.05)
    np.testing.assert_allclose(plant.sma_state.temperature_K, settled, atol=1e-5)
    np.testing.assert_allclose(plant.sma_state.martensite_fraction, martensite, atol=1e-9)


@pytest.mark.hostile("calibrations that find nothing")
def test_a_calibration_with_too_low_a_supply_voltage_exits_1_naming_it(capsys):
    assert main(["calibrate", "--set", "drive=voltage", "--set", "supply_voltage_V=1"]) == 1
    captured = capsys.readouterr()
    line, = captured.err.strip().splitlines()
    assert captured.out == "" and line.startswith("smamuscle: calibration failed: ")
    assert "the supply voltage 1 V is too low for the 90 °C hold" in line and "raise supply_voltage_V" in line
    assert "2.07 V across a hot wire" in line


def test_the_rig_refuses_a_bad_drive_or_supply_voltage():
    with pytest.raises(ValueError, match=r"drive must be one of 'current', 'voltage' .*got 'pwm'"):
        Rig(drive="pwm")
    for bad in (0.0, -3.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="supply_voltage_V must be a finite number > 0 V"):
            Rig(drive="voltage", supply_voltage_V=bad)


@pytest.mark.hostile("arguments and parameters")
@pytest.mark.parametrize("setting, says", [
    ("drive=pwm", "parameter drive=pwm is not allowed: it must be one of current, voltage"),
    ("supply_voltage_V=0", "parameter supply_voltage_V=0 is not allowed: it must be a finite number > 0"),
    ("supply_voltage_V=nan", "parameter supply_voltage_V=nan is not allowed"),
])
def test_a_bad_drive_setting_exits_2_in_one_line(capsys, setting, says):
    assert main(["run", "sma-kalman", "--set", "drive=voltage", "--set", setting]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and says in captured.err


def test_the_calibration_key_holds_the_drive_and_only_the_limit_that_applies():
    base = rig_parameters("isometric")

    def key(**values):
        return calibrate.cache_key(rig("isometric", base.with_values(**values)))
    current, voltage = key(), key(drive="voltage")
    assert current != voltage != key(drive="voltage", supply_voltage_V=3.0)
    assert key(supply_voltage_V=3.0) == current                            # unused by a current drive
    assert key(drive="voltage", heater_current_A=0.3) == voltage           # unused by a voltage drive
    assert key(heater_current_A=0.3) != current
    as_dict = rig("isometric", base.with_values(drive="voltage")).as_dict()
    assert as_dict["drive"] == "voltage" and as_dict["supply_voltage_V"] == 2.5


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in catalog.names() if n.startswith("sma-")])
def test_every_physics_scenario_runs_on_a_voltage_drive(name, tmp_path):
    out = tmp_path / "run.json"
    assert main(["run", name, "--set", "drive=voltage", "--set", "supply_voltage_V=3", "--steps", "4",
                 "--json", str(out)]) == 0
    run = json.loads(out.read_text())
    assert run["parameters"]["drive"] == "voltage" and run["parameters"]["supply_voltage_V"] == 3.0
    assert run["joule_energy_J"] > 0
