"""The virtual constant-load thermal cycle (issue 19, `smamuscle wire test`): the E3097
analysis against a hand-solved loop, the default wire's loop against its datasheet bands,
and the command's contract."""
import json

import numpy as np
import pytest

from smamuscle.cli import main
from smamuscle.physics import datasheet, e3097, sma
from smamuscle.physics.wire import WireParams

P = WireParams()
STRESSES_MPA = (50.0, 100.0, 150.0, 172.0, 200.0)

# --- the analysis, on a piecewise-linear loop solved by hand ---------------------------------
# heating (20 → 120 °C): martensite line ε_M = 5.0 + 0.01 (T − 20) up to A_s = 60, a straight
# drop to the austenite line ε_A = 1.0 + 0.02 (T − 20) at A_f = 80; cooling: ε_A down to
# M_s = 50, a straight rise to ε_M at M_f = 30. ε_cold = ε_M(20) = 5.0, ε_hot = ε_A(120) = 3.0,
# so x = (ε − 3)/2; on the heating drop ε = 5.4 − 0.16 (T − 60), on the cooling rise
# ε = 1.6 + 0.175 (50 − T).
HEATING = {"0.9": 60 + 0.6 / 0.16, "0.5": 60 + 1.4 / 0.16, "0.1": 60 + 2.2 / 0.16}       # 63.75, 68.75, 73.75
COOLING = {"0.1": 50 - 1.6 / 0.175, "0.5": 50 - 2.4 / 0.175, "0.9": 50 - 3.2 / 0.175}   # 40.86, 36.29, 31.71
TANGENT = {"As": 60.0, "Af": 80.0, "Ms": 50.0, "Mf": 30.0}        # the kinks: the lines are the loop's own


def hand_loop(step_K=0.5, low=20.0):
    up = np.arange(low, 120.0 + step_K / 2, step_K)
    down = up[::-1]
    heating = np.interp(up, [20, 60, 80, 120], [5.0, 5.4, 2.2, 3.0])
    cooling = np.interp(down, [20, 30, 50, 120], [5.0, 5.1, 1.6, 3.0])
    return np.r_[up, down[1:]], np.r_[heating, cooling[1:]]


def assert_loop(loop, scale=1.0, atol=1e-9):
    assert loop.actuation_strain == pytest.approx(2.0 * scale, abs=atol * scale)
    for found, expected in ((loop.heating, HEATING), (loop.cooling, COOLING), (loop.tangent, TANGENT)):
        assert list(found) == list(expected)
        assert found == pytest.approx(expected, abs=atol)
    assert loop.width == pytest.approx(HEATING["0.5"] - COOLING["0.5"], abs=2 * atol)


def test_the_analysis_finds_the_hand_solved_crossings_and_tangents():
    assert_loop(e3097.characterise(*hand_loop()))


def test_the_analysis_ignores_offset_and_scale_of_the_strain():
    temperature, strain = hand_loop()
    assert_loop(e3097.characterise(temperature, 0.3 + 2.0 * strain), scale=2.0)


def test_the_analysis_stands_noise():
    rng = np.random.default_rng(3097)
    temperature, strain = hand_loop(step_K=0.1)
    noisy = strain + rng.normal(0.0, 0.005, strain.shape)       # 0.25 % of the stroke
    loop = e3097.characterise(temperature + rng.normal(0.0, 0.02, strain.shape), noisy)
    assert loop.heating == pytest.approx(HEATING, abs=0.2) and loop.cooling == pytest.approx(COOLING, abs=0.2)
    assert loop.tangent == pytest.approx(TANGENT, abs=0.3)


def test_a_level_never_reached_is_nan_and_the_rest_still_stands():
    temperature, strain = hand_loop()
    keep = temperature >= 33.0                                   # cooling stops before x = 0.9
    keep[:np.argmax(temperature)] = True
    loop = e3097.characterise(temperature[keep], strain[keep])
    assert np.isnan(loop.cooling["0.9"]) and loop.cooling["0.5"] == pytest.approx(COOLING["0.5"])
    assert loop.tangent == pytest.approx(TANGENT)                # the martensite line from heating
    assert np.isnan(e3097.first_crossing([1.0, 2.0], [1.0, 0.95], 0.5, rising=False))


# --- the default wire in the virtual furnace ----------------------------------------------------

@pytest.fixture(scope="module")
def rows():
    return {row["stress_MPa"]: row for row in datasheet.thermal_cycle_rows(P, STRESSES_MPA, 30.0, 140.0)}


def bands_C(stress_MPa):
    """The datasheet's A and M bands (at 172 MPa) shifted to ``stress_MPa`` by σ/C (eq P)."""
    da = (stress_MPa - 172.0) * 1e6 / P.clausius_austenite_Pa_K
    dm = (stress_MPa - 172.0) * 1e6 / P.clausius_martensite_Pa_K
    return (68.0 + da, 78.0 + da), (42.0 + dm, 52.0 + dm)


@pytest.mark.physics
@pytest.mark.parametrize("stress", STRESSES_MPA)
def test_the_crossings_lie_in_the_stress_shifted_datasheet_bands(rows, stress):
    """The datasheet's band ends, shifted by σ/C, bound the crossings up to the classes'
    tails (2 K spreads: the 0.9 heating crossing lies 0.3-0.5 K below A_s), E3097's tangent
    construction finds them within 1.5 K (measured: 1.2 K), and the width is the distance
    between the band middles."""
    (a_s, a_f), (m_f, m_s) = bands_C(stress)
    row = rows[stress]
    assert all(a_s - 1.0 < t < a_f for t in row["heating_C"].values()), row["heating_C"]
    assert all(m_f < t < m_s for t in row["cooling_C"].values()), row["cooling_C"]
    found = row["tangent_C"]
    assert found == pytest.approx({"As": a_s, "Af": a_f, "Ms": m_s, "Mf": m_f}, abs=1.5)
    assert found["As"] < found["Af"] and found["Mf"] < found["Ms"]
    assert row["width_K"] == pytest.approx((a_s + a_f) / 2 - (m_s + m_f) / 2, abs=0.3)


@pytest.mark.physics
def test_the_actuation_strain_at_the_datasheet_stress_is_the_models_stroke(rows):
    sigma, strain = 172e6, rows[172.0]["actuation_strain_percent"] / 100
    assert strain == pytest.approx(P.max_recoverable_strain, abs=0.005)        # about 4 %
    elastic = sigma / P.modulus_martensite_Pa - sigma / P.modulus_austenite_Pa
    thermal = P.thermal_expansion_martensite_per_K * 10.0 - P.thermal_expansion_austenite_per_K * 120.0
    assert strain == pytest.approx(P.max_recoverable_strain + elastic + thermal, abs=1e-4)   # 30 and 140 °C


@pytest.mark.physics
def test_more_stress_shifts_the_temperatures_by_delta_sigma_over_c(rows):
    """100 → 200 MPa moves every crossing and tangent by Δσ/C = 9.71 K, to 0.2 K (measured
    9.54-9.71: the normalised strain's elastic and thermal terms change with the stress)."""
    low, high = rows[100.0], rows[200.0]
    for key, c in (("heating_C", P.clausius_austenite_Pa_K), ("cooling_C", P.clausius_martensite_Pa_K)):
        for level in ("0.9", "0.5", "0.1"):
            assert high[key][level] - low[key][level] == pytest.approx(100e6 / c, abs=0.2)
    for name in ("As", "Af", "Ms", "Mf"):
        assert high["tangent_C"][name] - low["tangent_C"][name] == pytest.approx(100e6 / 10.3e6, abs=0.2)


#: the default wire with spreads that grow with stress (the measured lot's are 0.032 and 0 K/MPa)
GROWN = P.replace(transition_spread_low_growth_K_Pa=0.03e-6, transition_spread_high_growth_K_Pa=0.01e-6)


@pytest.mark.physics
@pytest.mark.parametrize("stress", [50.0, 200.0])
def test_spreads_that_grow_with_stress_are_the_spreads_at_that_stress(stress):
    """At σ, a wire whose spreads grow by 0.03 and 0.01 K/MPa has the loop of a wire whose
    spreads are 2 + 0.03 σ and 2 + 0.01 σ K; each class keeps its hysteresis width."""
    fixed = P.replace(transition_spread_low_K=2.0 + 0.03 * stress, transition_spread_high_K=2.0 + 0.01 * stress)
    grown_row, fixed_row = (datasheet.thermal_cycle_rows(w, [stress], 10.0, 170.0)[0] for w in (GROWN, fixed))
    for key in ("heating_C", "cooling_C", "tangent_C"):
        assert grown_row[key] == pytest.approx(fixed_row[key], abs=1e-9), key
    assert grown_row["curve"]["strain"] == pytest.approx(fixed_row["curve"]["strain"], abs=1e-12)
    heating, cooling = GROWN.class_offsets_K(stress * 1e6)
    assert heating - cooling == pytest.approx(np.subtract(*P.class_offsets_K()), abs=1e-12)
    assert fixed_row["heating_C"] != pytest.approx(datasheet.thermal_cycle_rows(P, [stress], 10.0, 170.0)[0]
                                                   ["heating_C"], abs=0.1)        # the growth shows


@pytest.mark.physics
@pytest.mark.parametrize("wire", [P, GROWN], ids=["default", "spreads grow with stress"])
def test_the_furnace_step_is_the_heated_wire_model_without_its_lag(wire):
    """Along the temperatures a Joule-heated wire under the same dead load goes through
    (sma.step, 4 ms), the furnace step (sma.step_at_temperature, exact) finds the same
    phase, up to the heated scheme's lag: the largest difference is 0.0008 at 4 ms, 0.0002
    at 2 ms, below 0.0001 at 1 ms (the implicit phase step; the linear step it replaced
    lagged by 0.045, 0.020, 0.011). Spreads that grow with stress (their classes moved by
    σ⁺ in both steps) keep it."""
    P = wire
    sigma, n, n_on = 172e6, 1750, 625
    heated = furnace = sma.initial_state(P, (1,), sma.oriented_share(P, sigma))
    for k in range(n):
        heated, _ = datasheet.step_at_stress(P, heated, P.rated_current_A if k < n_on else 0.0, sigma, 4e-3)
        furnace, strain = sma.step_at_temperature(P, furnace, heated.temperature_K, sigma)
        assert abs(heated.martensite_fraction[0] - furnace.martensite_fraction[0]) < 0.002
        assert abs(heated.detwinned_fraction[0] - furnace.detwinned_fraction[0]) < 0.002
    assert furnace.temperature_K[0] == heated.temperature_K[0] and furnace.martensite_fraction[0] == 1.0
    stress = sma.stress_Pa(P, strain, furnace.temperature_K, furnace.martensite_fraction, furnace.detwinned_fraction)
    assert stress[0] == pytest.approx(sigma, rel=1e-12)               # the load is held exactly


# --- the command ------------------------------------------------------------------------------------

@pytest.mark.physics
def test_wire_test_writes_json_and_plot_then_prints_the_table(tmp_path, capsys):
    out, png = tmp_path / "cycle.json", tmp_path / "cycle.png"
    assert main(["wire", "test", "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    assert list(data) == ["wire", "rows"]
    assert data["wire"]["name"] == "Flexinol 0.100 mm LT"
    assert data["wire"]["austenite_start_C"] == {"value": 68.0, "unit": "°C",
                                                 "source": "[D] LT alloy, at transformation_stress_MPa"}
    assert [row["stress_MPa"] for row in data["rows"]] == [50.0, 100.0, 150.0, 200.0]
    for row in data["rows"]:
        assert list(row) == ["stress_MPa", "actuation_strain_percent", "heating_C", "cooling_C", "width_K",
                             "tangent_C", "curve"]
        assert list(row["heating_C"]) == ["0.9", "0.5", "0.1"] and list(row["cooling_C"]) == ["0.1", "0.5", "0.9"]
        assert list(row["tangent_C"]) == ["As", "Af", "Ms", "Mf"] and list(row["curve"]) == ["temperature_C", "strain"]
        curve = row["curve"]
        assert len(curve["temperature_C"]) == len(curve["strain"]) == 2201          # 0.1 K steps, up and down
        assert curve["temperature_C"][0] == curve["temperature_C"][-1] == 30.0 and max(curve["temperature_C"]) == 140.0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("Flexinol 0.100 mm LT, constant load, 30 → 140 → 30 °C at 10 K/min")
    assert table[1].startswith("| stress (MPa) | actuation strain (%) | heating 0.9 / 0.5 / 0.1 (°C) |")
    assert [line.split(" | ")[0] for line in table[3:]] == ["| 50", "| 100", "| 150", "| 200"]


@pytest.mark.hostile("wire files and wire tests")
@pytest.mark.parametrize("argv, needle", [
    (["--stress-MPa", "abc"], "expected stresses in MPa separated by commas"),
    (["--stress-MPa", "50,0"], "a stress must be > 0 and <= 600 MPa"),
    (["--stress-MPa", "700"], "a stress must be > 0 and <= 600 MPa"),
    (["--from-C", "140", "--to-C", "30"], "--from-C 140 must lie below --to-C 30"),
    (["--from-C", "warm"], "expected a temperature in °C"),
    (["--rate-K-per-min", "0"], "must be a finite number > 0"),
    (["--rate-K-per-min", "-5"], "must be a finite number > 0"),
    (["--from-C", "45"], "not below M_f at 50 MPa (30.2 °C)"),
    (["--to-C", "80"], "not above A_f at 200 MPa (80.7 °C)"),
    (["--set", "wire=nope.toml"], "wire 'nope.toml': no such file"),
    (["--set", "wire=bad.toml"], "bad.toml:1: austenite_start_C is in °C, not 'K'"),
    (["--set", "hold_temperature_C=80"], "unknown parameter 'hold_temperature_C'; valid names: wire"),
])
def test_bad_input_exits_2_in_one_line_and_writes_nothing(tmp_path, capsys, argv, needle):
    (tmp_path / "bad.toml").write_text('austenite_start_C = { value = 341.15, unit = "K" }\n', encoding="utf-8")
    out = tmp_path / "x.json"
    assert main(["wire", "test", *argv, "--json", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and needle in captured.err and captured.out == ""
    assert not out.exists()


def test_wire_needs_a_subcommand(capsys):
    assert main(["wire"]) == 2
    assert "required: {test,fit}" in capsys.readouterr().err
