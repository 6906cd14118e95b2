"""`smamuscle wire fit` (issue 19, point 3): a wire fitted to measured constant-stress loops.
The model's own loops give back their wire; an independent closed-form oracle (logistic
branches, not the model) is predicted at held-out stresses; bad data exits 2 in one line."""
import io
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

from smamuscle.cli import main
from smamuscle.physics import datasheet, e3097, fit
from smamuscle.physics.wire import ZERO_CELSIUS_K, WireParams

ROOT = Path(__file__).resolve().parents[2]
K = ZERO_CELSIUS_K
#: a non-default wire: A_s 5 K warmer, wider bands, C_A 8 and C_M 9 MPa/K, ε_L 4.5 %
KNOWN = WireParams().replace(austenite_start_K=K + 73.0, austenite_finish_K=K + 90.0, martensite_start_K=K + 50.0,
                             martensite_finish_K=K + 34.0, clausius_austenite_Pa_K=8e6, clausius_martensite_Pa_K=9e6,
                             max_recoverable_strain=0.045)


def write_loop(path, temperature, strain, stress, header="temperature_C,strain,stress_MPa", sep=","):
    lines = [header] + [sep.join(f"{v:.9g}" for v in row) for row in zip(temperature, strain, stress)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def model_loops(tmp_path, stresses=(100.0, 200.0)):
    paths = []
    for row in datasheet.thermal_cycle_rows(KNOWN, stresses, 20.0, 150.0):
        curve, sigma = row["curve"], row["stress_MPa"]
        strain = np.array(curve["strain"]) + 0.01 * sigma / 100       # a different offset per file
        paths.append(write_loop(tmp_path / f"model_{sigma:g}.csv", curve["temperature_C"], strain,
                                np.full(strain.size, sigma)))
    return paths


class _Terminal(io.StringIO):
    """A stderr that says it is a terminal, to see the progress bar."""

    def isatty(self):
        return True


@pytest.mark.physics
def test_the_models_own_loops_give_back_its_wire(tmp_path, capsys, monkeypatch):
    out, terminal = tmp_path / "fitted.toml", _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert main(["wire", "fit", *map(str, model_loops(tmp_path)), "--out", str(out)]) == 0
    assert "wire fit" in terminal.getvalue() and "/17 [" in terminal.getvalue()      # its progress, on a terminal
    wire = WireParams.from_toml(out)
    for name in ("austenite_start_K", "austenite_finish_K", "martensite_start_K", "martensite_finish_K"):
        assert getattr(wire, name) == pytest.approx(getattr(KNOWN, name), abs=0.01), name
    assert wire.clausius_austenite_Pa_K == pytest.approx(8e6, rel=1e-4)
    assert wire.clausius_martensite_Pa_K == pytest.approx(9e6, rel=1e-4)
    assert wire.max_recoverable_strain == pytest.approx(0.045, abs=1e-5)
    assert wire.transition_spread_low_growth_K_Pa == wire.transition_spread_high_growth_K_Pa == 0.0   # at the bound
    assert wire.modulus_austenite_Pa == KNOWN.modulus_austenite_Pa                     # not determined: kept
    assert wire.sources["austenite_start_K"].startswith("fitted by smamuscle wire fit to model_100.csv at 100 MPa")
    assert wire.sources["modulus_austenite_Pa"] == KNOWN.sources["modulus_austenite_Pa"]
    table = capsys.readouterr().out
    assert "| austenite_start_C | 73 | °C |" in table and "| clausius_martensite_MPa_K | 9 | MPa/K |" in table
    assert "| model_200.csv | 200 | +0.0 / +0.0 / +0.0 | +0.0 / +0.0 / +0.0 | +0.00 | 0.00 |" in table
    assert main(["wire", "test", "--set", f"wire={out}", "--stress-MPa", "150", "--from-C", "10"]) == 0  # read by all


# --- an independent oracle: logistic branches whose midpoints shift by σ/C -------------------------
ORACLE_STRESSES = (100.0, 140.0, 180.0, 220.0)
ORACLE = {"T50_heating": 88.0, "T50_cooling": 60.0, "C_A": 8.0, "C_M": 9.0, "s": 3.0, "stroke": 0.045}


def oracle_loop(stress, step_K=0.25, lower_tail_growth=0.0):
    """Strain = offset + stroke · (1 − logistic((T − T50(σ)) / s)) per branch, T50 = T50(172) + (σ − 172)/C;
    below T50 on heating the scale is s + ``lower_tail_growth`` (σ − 100) (K/MPa): a lower tail
    that lengthens with stress, as measured Flexinol loops' does."""
    o = ORACLE
    up = np.arange(20.0, 150.0 + step_K / 2, step_K)
    temperature = np.r_[up, up[-2::-1]]
    heating = np.arange(temperature.size) <= up.size - 1
    t50 = np.where(heating, o["T50_heating"] + (stress - 172) / o["C_A"], o["T50_cooling"] + (stress - 172) / o["C_M"])
    scale = np.where(heating & (temperature < t50), o["s"] + lower_tail_growth * (stress - 100.0), o["s"])
    strain = 0.002 + o["stroke"] * (1 - 1 / (1 + np.exp(-(temperature - t50) / scale)))
    return temperature, strain


@pytest.mark.physics
@pytest.mark.parametrize("lower_tail_growth", [0.0, 0.05])
def test_a_fit_on_two_stresses_predicts_an_independent_oracle_between_them(tmp_path, lower_tail_growth):
    """Held out, within the goals (3 K, 0.2 % strain, 2 K); and the two loops it was fitted
    on within 3 K at every crossing. With a lower heating tail whose logistic scale grows
    by 0.05 K/MPa, class spreads that keep their length (no growth) left 4.6 K there; with
    their growth fitted, 2.4 K."""
    loops = [fit.read_loop(write_loop(tmp_path / f"oracle_{s:g}.csv", *oracle_loop(s, 0.25, lower_tail_growth),
                                      np.full(1041, s))) for s in ORACLE_STRESSES]
    fitted = fit.fit_wire([loops[0], loops[-1]])
    assert max(abs(v) for r in fitted.residuals for v in (*r.heating_K.values(), *r.cooling_K.values())) <= 3.0
    held = loops[1:-1]
    rows = fit.virtual_rows(fitted.wire, [m.stress_MPa for m in held], 20.0, 150.0)
    for loop, row in zip(held, rows):
        measured = e3097.characterise(loop.temperature_C, loop.strain)
        for branch in ("heating", "cooling"):
            assert getattr(measured, branch) == pytest.approx(row[f"{branch}_C"], abs=3.0)
        assert 100 * measured.actuation_strain == pytest.approx(row["actuation_strain_percent"], abs=0.2)
        assert measured.width == pytest.approx(row["width_K"], abs=2.0)


# --- bad data ------------------------------------------------------------------------------------------
GOOD = ["temperature_C,strain,stress_MPa"] + [f"{t},{e},100" for t, e in zip(*oracle_loop(100.0, step_K=2.0))]


def edited(line: int, text: str) -> list[str]:
    return GOOD[:line - 1] + [text] + GOOD[line:]


BAD = [
    (["temperature_C,strain"] + [r.rsplit(",", 1)[0] for r in GOOD[1:]], 1, "no stress column"),
    (GOOD[:60], 60, "not one full cycle: the cooling branch"),
    (edited(5, "28,nan,100"), 5, "the strain is nan; every value must be finite"),
    (edited(7, "inf,0.04,100"), 7, "the temperature is inf"),
    (edited(9, "36,0.04,abc"), 9, "the stress 'abc' is not a number"),
    (edited(11, "40,0.04"), 11, "2 cells, the header needs 3"),
    (GOOD[:40] + [r.rsplit(",", 1)[0] + ",140" for r in GOOD[40:]], 14, "more than 10% from the file's 140 MPa"),
    ([], 1, "empty"),
]


@pytest.mark.hostile("wire files and wire tests")
@pytest.mark.parametrize("lines, line, needle", BAD)
def test_bad_data_exits_2_in_one_line_naming_the_file_and_line(tmp_path, capsys, lines, line, needle):
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n", encoding="utf-8")
    good = tmp_path / "good.csv"
    good.write_text("\n".join([GOOD[0]] + [r.rsplit(",", 1)[0] + ",200" for r in GOOD[1:]]) + "\n", encoding="utf-8")
    out = tmp_path / "fitted.toml"
    assert main(["wire", "fit", str(good), str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bad}:{line}: " in err and needle in err, err
    assert not out.exists()


@pytest.mark.hostile("wire files and wire tests")
def test_one_stress_cannot_give_c_and_exits_2(tmp_path, capsys):
    paths = [tmp_path / f"{n}.csv" for n in "ab"]
    for path in paths:
        path.write_text("\n".join(GOOD) + "\n", encoding="utf-8")
    out = tmp_path / "fitted.toml"
    assert main(["wire", "fit", *map(str, paths), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "every file is at about 100 MPa; C_A and C_M need loops at two stresses" in err
    assert not out.exists()


HEADERS = [("temperature_C,strain,stress_MPa", ","), ("Temperature,Strain,Stress", ","),
           ("TEMPERATURE_C STRAIN STRESS_MPA", " "), ("Temperature\tStrain\tStress", "\t"),
           ("Stress, Temperature, Strain", ", ")]


@pytest.mark.parametrize("header, sep", HEADERS)
def test_header_names_and_separators(tmp_path, header, sep):
    temperature, strain = oracle_loop(100.0, step_K=1.0)
    columns = {"t": temperature, "e": strain, "s": np.full(temperature.size, 100.0)}
    order = ["s", "t", "e"] if header.startswith("Stress") else ["t", "e", "s"]
    loop = fit.read_loop(write_loop(tmp_path / "loop.txt", *(columns[c] for c in order), header=header, sep=sep))
    assert loop.stress_MPa == 100.0 and loop.temperature_C == pytest.approx(temperature)
    assert loop.strain == pytest.approx(strain) and loop.loop.heating["0.5"] == pytest.approx(79.0, abs=0.1)


@pytest.mark.physics
def test_the_holdout_script_runs_on_a_folder_of_loops(tmp_path, capsys, monkeypatch):
    for s in (100.0, 150.0, 200.0):
        write_loop(tmp_path / f"loop_{s:g}.csv", *oracle_loop(s, step_K=0.5), np.full(521, s))
    monkeypatch.setattr(sys, "argv", ["wire_holdout.py", str(tmp_path)])
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(ROOT / "scenarios" / "wire_holdout.py"), run_name="__main__")
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert "held out: loop_150.csv at 150 MPa" in out
    assert "| heating 0.5 (°C) |" in out and "| width (K) |" in out and "met (±3)" in out
