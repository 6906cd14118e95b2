"""The calibration cache survives damage, odd settings and unwritable folders (issue 10)."""
import json

import pytest

from smamuscle.physics import calibrate
from smamuscle.physics.rigs import rig, rig_parameters

pytestmark = pytest.mark.physics


@pytest.fixture(scope="module")
def good():
    """A valid calibration of the default rig, as its JSON fields."""
    return calibrate.cached_calibration(rig("isometric", rig_parameters("isometric"))).as_dict()


@pytest.mark.parametrize("damage, field", [
    (lambda d: [1, 2, 3], "JSON object"),
    (lambda d: None, "JSON object"),
    (lambda d: {**d, "force_row": d["force_row"][:-1]}, "force_row"),
    (lambda d: {**d, "force_row": ["a"] * len(d["force_row"])}, "force_row"),
    (lambda d: {**d, "force_row_variance": [float("nan")] * len(d["force_row"])}, "force_row_variance"),
    (lambda d: {**d, "force_row_variance": [-1.0] * len(d["force_row"])}, "must not be negative"),
    (lambda d: {**d, "delay_states_heating": -1}, "delay_states_heating"),
    (lambda d: {**d, "unit_output": 0}, "unit_output"),
    (lambda d: {k: v for k, v in d.items() if k != "K"}, "'K' is missing"),
    (lambda d: {**d, "n_units": 0}, "n_units"),
    (lambda d: {**d, "heating_curve": ["x"]}, "heating_curve"),
])
def test_a_damaged_calibration_is_refused_naming_the_field(good, damage, field):
    with pytest.raises(ValueError, match=field):
        calibrate.Calibration.from_dict(damage(dict(good)))


def test_a_damaged_cache_file_is_reported_once_by_name_and_replaced(good, tmp_path, capsys):
    the_rig = rig("isometric", rig_parameters("isometric"))
    path = tmp_path / "calibration-x.json"
    path.write_text(json.dumps({**good, "unit_output": 0}))
    for _ in range(2):
        result = calibrate._from_disk_or_calibrate(the_rig, path)
    assert result.unit_output == pytest.approx(good["unit_output"])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "unit_output" in err[0] and "recalibrating" in err[0]
    assert calibrate.Calibration.from_dict(json.loads(path.read_text())).unit_output == result.unit_output
    assert [p.name for p in tmp_path.iterdir()] == [path.name]        # no temporary file left


@pytest.mark.parametrize("setting", ["", "   "])
def test_an_empty_cache_setting_means_the_default_folder(monkeypatch, tmp_path, setting):
    monkeypatch.setenv("SMAMUSCLE_CACHE", setting)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert calibrate.cache_dir() == tmp_path / ".cache" / "smamuscle"


def test_an_unwritable_cache_is_reported_once_and_the_run_goes_on(good, tmp_path, capsys):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    path = blocker / "calibration-x.json"                 # its parent is a file: mkdir fails
    the_rig = rig("isometric", rig_parameters("isometric"))
    for _ in range(2):
        assert good["K"] == calibrate._from_disk_or_calibrate(the_rig, path).K
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write the calibration cache" in err[0] and "SMAMUSCLE_CACHE" in err[0]


def test_a_cache_file_that_is_not_text_is_reported_and_replaced(good, tmp_path, capsys):
    path = tmp_path / "calibration-y.json"
    path.write_bytes(b"\xff\xfe\x00 not utf-8")
    result = calibrate._from_disk_or_calibrate(rig("isometric", rig_parameters("isometric")), path)
    assert good["K"] == result.K and str(path) in capsys.readouterr().err
    assert json.loads(path.read_text())["K"] == good["K"]


def _parsed_imports(source):
    """The oracle of calibrate._package_imports: Python's own parser."""
    import ast
    level = 2 if source.parent.name == "physics" else 1
    found = set()
    for node in ast.walk(ast.parse(source.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == level:
            found |= {node.module} if node.module else {a.name for a in node.names}
    return {name.split(".")[0] for name in found}


def test_the_code_fingerprint_finds_every_relative_import_the_parser_finds(tmp_path):
    from pathlib import Path
    here = Path(calibrate.__file__).parent
    for source in sorted(here.glob("*.py")) + sorted(here.parent.glob("*.py")):
        assert calibrate._package_imports(source) >= _parsed_imports(source), source.name
    odd = tmp_path / "physics" / "odd.py"
    odd.parent.mkdir()
    odd.write_text("from .. import (markov,  # the chain (f(x))\n    plant as p)\n"
                   "from .. import control, \\\n    estimate\nif True:\n    from ..trace import Trace\n"
                   "from . import sma\nfrom .. import(reference)\n"
                   "from..metrics import x\nfrom .. import files; y = 1\nimport os; from .. import params\n"
                   "try: from ..scenario import Scenario\nexcept ImportError: pass\n")
    expected = {"markov", "plant", "control", "estimate", "trace", "reference", "metrics", "files", "params",
                "scenario"}
    assert _parsed_imports(odd) == expected
    assert calibrate._package_imports(odd) >= expected             # more (the alias p) only adds a name
