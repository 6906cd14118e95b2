"""Wire files (issue 19): every WireParams constant in TOML with its unit and source, read back
bit for bit; the shipped default is WireParams(); a wire file is chosen by --set wire=PATH."""
import json
import re

import numpy as np
import pytest

from smamuscle.cli import main
from smamuscle.physics.wire import (
    BUILT_IN_WIRES,
    DEFAULT_SOURCES,
    FILE_FIELDS,
    WireParams,
    load_wire,
)

DEFAULT = WireParams()


def same_values(a: WireParams, b: WireParams) -> bool:
    """Every physical field bit for bit (None only where the other is None)."""
    return all((x is None and y is None) or (x is not None and y is not None and
                                             np.float64(x).tobytes() == np.float64(y).tobytes())
               for x, y in ((getattr(a, f), getattr(b, f)) for f in FILE_FIELDS))


def test_the_shipped_file_is_the_default_wire_exactly():
    path = BUILT_IN_WIRES["flexinol-100-lt"]
    shipped = WireParams.from_toml(path)
    assert same_values(shipped, DEFAULT)
    assert (shipped.name, shipped.description, dict(shipped.sources)) == \
        (DEFAULT.name, DEFAULT.description, dict(DEFAULT.sources))
    assert path.read_text(encoding="utf-8") == DEFAULT.to_toml()      # regenerate: WireParams().write_toml(path)


def test_every_field_states_its_unit_and_source_in_human_units():
    text = DEFAULT.to_toml()
    for name, spec in FILE_FIELDS.items():
        line = next(line for line in text.splitlines() if line.startswith(spec.key + " "))
        assert f'unit = "{spec.unit}"' in line and f'source = "{DEFAULT_SOURCES[name]}"' in line
    assert re.search(r'^austenite_start_C +=.*value = 68\.0,', text, re.M)
    assert re.search(r'^transformation_stress_MPa +=.*value = 172\.0,', text, re.M)
    assert re.search(r'^diameter_mm +=.*value = 0\.1,', text, re.M)
    assert re.search(r'^installation_temperature_C +=.*value = "ambient",', text, re.M)
    document = DEFAULT.document()
    assert document["name"] == "Flexinol 0.100 mm LT"
    assert document["resistivity_austenite_uohm_cm"] == {"value": 100.0, "unit": "µΩ·cm",
                                                         "source": DEFAULT_SOURCES["resistivity_austenite_ohm_m"]}


def test_a_round_trip_is_bit_for_bit_for_any_values(tmp_path, rng):
    path = tmp_path / "wire.toml"
    for trial in range(200):
        changes = {name: getattr(DEFAULT, name) * float(np.exp(rng.normal(0.0, 0.02)))
                   for name in FILE_FIELDS if getattr(DEFAULT, name) is not None and rng.random() < 0.5}
        if trial % 2:
            changes["installation_temperature_K"] = 290.0 + rng.random()
        try:
            wire = DEFAULT.replace(**changes, name=f"wire {trial}", description='quotes " and \\ and °')
        except ValueError:                      # a draw that breaks M_f < M_s < A_s < A_f
            continue
        wire.write_toml(path)
        back = WireParams.from_toml(path)
        assert same_values(back, wire) and back.name == wire.name and back.description == wire.description
        assert back.to_toml() == wire.to_toml()


def test_a_partial_file_changes_only_its_fields(tmp_path):
    path = tmp_path / "warm_lot.toml"
    path.write_text('austenite_start_C = { value = 70.5, unit = "°C", source = "our DSC" }\n'
                    'modulus_martensite_GPa = { value = 30, unit = "GPa" }\n', encoding="utf-8")
    wire = load_wire(str(path))
    assert wire.austenite_start_K == 70.5 + 273.15 and wire.modulus_martensite_Pa == 30e9
    assert wire.sources["austenite_start_K"] == "our DSC" and wire.sources["modulus_martensite_Pa"] == ""
    assert wire.name == "warm_lot"                                   # no name: the file's stem
    untouched = [f for f in FILE_FIELDS if f not in ("austenite_start_K", "modulus_martensite_Pa")]
    assert same_values(wire.replace(austenite_start_K=DEFAULT.austenite_start_K,
                                    modulus_martensite_Pa=DEFAULT.modulus_martensite_Pa), DEFAULT)
    assert all(wire.sources[f] == DEFAULT_SOURCES[f] for f in untouched)


def test_a_changed_value_loses_its_source():
    wire = DEFAULT.replace(diameter_m=150e-6, length_m=DEFAULT.length_m)
    assert "diameter_m" not in wire.sources and wire.sources["length_m"] == DEFAULT_SOURCES["length_m"]
    assert 'diameter_mm' in wire.to_toml() and 'value = 0.15,' in wire.to_toml()


@pytest.mark.hostile("wire files and wire tests")
@pytest.mark.parametrize("text, line, needle", [
    ('name = "x"\ndiametr_mm = { value = 0.1, unit = "mm" }\n', 2,
     "unknown key 'diametr_mm'; did you mean diameter_mm?"),
    ('name = "x"\n\naustenite_start_C = { value = 341.15, unit = "K" }\n', 3,
     "is in °C, not 'K': give its value in °C"),
    ('austenite_start_C = 68.0\n', 1, 'write austenite_start_C as austenite_start_C = { value = ..., unit = "°C"'),
    ('diameter_mm = { value = "thin", unit = "mm" }\n', 1, "value must be a number in mm, got 'thin'"),
    ('diameter_mm = { value = true, unit = "mm" }\n', 1, "value must be a number in mm"),
    ('diameter_mm = { value = 0.1, unit = "mm", colour = "grey" }\n', 1, "write diameter_mm as"),
    ('name = 3\n', 1, "name must be a string in quotes"),
    ('name = "x"\nx = = 3\ndescription = ""\n', 2, "not a valid TOML file"),
    ('name = "x"\nmartensite_start_C = { value = 90.0, unit = "°C" }\n', 2, "M_f < M_s < A_s < A_f"),
    ('name = "x"\ndiameter_mm = { value = -0.1, unit = "mm" }\n', 2, "diameter_m must be > 0"),
    ('name = "x"\ndiameter_mm = { value = nan, unit = "mm" }\n', 2, "diameter_m must be finite"),
    ('name = "x"\ntransition_spread_low_growth_K_MPa = { value = 0.1, unit = "K/MPa" }\n', 2,
     "would lower the first classes' transformation temperatures as the stress rises; keep it below 0.0633 K/MPa"),
    ('name = "x"\ntransition_spread_high_growth_K_MPa = { value = -0.01, unit = "K/MPa" }\n', 2,
     "transition_spread_high_growth_K_Pa must be >= 0"),
])
def test_a_bad_file_names_the_file_the_line_and_the_fix(tmp_path, text, line, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError) as caught:
        WireParams.from_toml(path)
    message = str(caught.value)
    assert message.startswith(f"{path}:{line}: ") and needle in message and "\n" not in message


@pytest.mark.hostile("wire files and wire tests")
def test_missing_and_unreadable_files_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="no such file; give the path of a wire file"):
        load_wire(str(tmp_path / "nope.toml"))
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="binary.toml: not a text file"):
        load_wire(str(tmp_path / "binary.toml"))


def test_per_unit_arrays_are_not_written():
    with pytest.raises(ValueError, match="per-unit arrays cannot be written"):
        DEFAULT.replace(diameter_m=np.full((1, 3), 100e-6)).to_toml()


@pytest.mark.physics
def test_the_calibration_key_follows_the_wire_values_not_its_path(tmp_path):
    from smamuscle.physics.calibrate import cache_key
    from smamuscle.physics.rigs import rig, rig_parameters
    base = rig_parameters("isometric")
    default = cache_key(rig("isometric", base))
    copy = tmp_path / "copy.toml"
    DEFAULT.write_toml(copy)
    assert cache_key(rig("isometric", base.with_values(wire=str(copy)))) == default   # same values, same key
    copy.write_text(copy.read_text(encoding="utf-8").replace('"[D] 0.004 in"', '"renamed"'), encoding="utf-8")
    assert cache_key(rig("isometric", base.with_values(wire=str(copy)))) == default   # sources do not enter
    DEFAULT.replace(austenite_start_K=DEFAULT.austenite_start_K + 1.0).write_toml(copy)
    assert cache_key(rig("isometric", base.with_values(wire=str(copy)))) != default   # an edit recalibrates


@pytest.mark.physics
def test_set_wire_runs_an_sma_scenario_on_that_wire(tmp_path, capsys):
    path = tmp_path / "warm.toml"
    path.write_text('name = "warm lot"\naustenite_start_C = { value = 70.0, unit = "°C" }\n', encoding="utf-8")
    out = tmp_path / "run.json"
    assert main(["run", "sma-kalman", "--steps", "3", "--set", f"wire={path}", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["parameters"]["wire"] == str(path)
    capsys.readouterr()                             # the run's lines (its rated-stress warning among them)
    assert main(["run", "sma-kalman", "--steps", "3", "--set", f"wire={tmp_path / 'nope.toml'}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.toml': no such file" in err


def test_set_wire_on_datasheet_changes_the_resistance_row(tmp_path, monkeypatch, capsys):
    from smamuscle.physics import datasheet
    monkeypatch.setattr(datasheet, "dead_load_times", lambda params: (1.0, 1.0, 0.04))    # the slow rows
    monkeypatch.setattr(datasheet, "isometric_times", lambda params: (1.4, 1.0, 1.0))
    monkeypatch.setattr(datasheet, "stroke_against_bias", lambda params: [(172.0, 4.0)])
    path, out = tmp_path / "thick.toml", tmp_path / "sheet.json"
    path.write_text('name = "Flexinol 0.150 mm LT"\ndiameter_mm = { value = 0.15, unit = "mm" }\n', encoding="utf-8")
    assert main(["datasheet", "--set", f"wire={path}", "--json", str(out)]) == 0
    rows = {row["id"]: row for row in json.loads(out.read_text())["rows"]}
    assert rows["resistance_ohm_per_m"]["model"] == pytest.approx(1e-6 / (np.pi / 4 * 0.15e-3 ** 2))   # 56.6 Ω/m
    assert "| resistance_ohm_per_m | 56.6 Ω/m |" in capsys.readouterr().out
    assert main(["datasheet", "--set", "hold_temperature_C=80"]) == 2
    assert "datasheet: unknown parameter 'hold_temperature_C'; valid names: wire" in capsys.readouterr().err
