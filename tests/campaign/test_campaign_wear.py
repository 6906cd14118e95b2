"""A campaign's energy and wear columns (issue 19): per run and per cell, NaN and null for
the abstract plant; a chunk an older version wrote without them is named and run again."""
import hashlib
import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from smamuscle import campaign as campaigns
from smamuscle import catalog
from smamuscle.cli import main
from smamuscle.montecarlo import montecarlo
from smamuscle.plant import WEAR

pytestmark = pytest.mark.physics

MIXED = """\
runs = 4
seed = 1
steps = 30
chunk_runs = 2

[grid]
scenario = ["paper-kalman", "sma-kalman"]
"""


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("wear")
    path = folder / "campaign.toml"
    path.write_text(MIXED)
    assert main(["campaign", str(path), "--out", str(folder / "out"), "--workers", "1"]) == 0
    return path, folder / "out"


def test_every_run_has_its_energy_and_wear_and_every_cell_their_statistics(mixed):
    path, out = mixed
    table = campaigns.read_runs(out)
    paper, physics = (table.filter(table.column("cell").to_numpy() == c) for c in (0, 1))
    for key in WEAR:
        assert np.isnan(paper.column(key).to_numpy()).all(), key
    mc = montecarlo(catalog.load("sma-kalman"), 4, seed=1, n_steps=30)    # the same runs, up to settling
    for key in WEAR:
        np.testing.assert_array_equal(physics.column(key).to_numpy(), mc.wear[key], err_msg=key)
    assert np.all(physics.column("joule_energy_J").to_numpy() > 0)
    assert np.all((physics.column("heater_on_fraction").to_numpy() > 0)
                  & (physics.column("heater_on_fraction").to_numpy() < 1))
    summary = json.loads((out / "summary.json").read_text())
    for key in WEAR:
        assert set(summary["cells"][0][key].values()) == {None}
        assert summary["cells"][1][key]["mean"] == pytest.approx(np.mean(mc.wear[key]), rel=1e-12)
    assert "peak_stress_MPa_max" in pq.read_table(out / "summary.parquet").column_names


def test_a_chunk_without_the_new_columns_is_named_and_run_again(mixed, tmp_path, capsys):
    path, out = mixed
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    name = "cell-0001-runs-00000002.parquet"
    chunk = copy / "runs" / name
    old = pq.read_table(chunk)
    pq.write_table(old.drop_columns(list(WEAR)).replace_schema_metadata(old.schema.metadata), chunk)
    state = json.loads((copy / "campaign.json").read_text())
    state["chunks"][name]["sha256"] = hashlib.sha256(chunk.read_bytes()).hexdigest()      # as it was listed
    (copy / "campaign.json").write_text(json.dumps(state))
    capsys.readouterr()
    assert main(["campaign", str(path), "--out", str(copy), "--verify"]) == 1
    err = capsys.readouterr().err
    assert f"3 of 4 chunks verified; {name} (wrong columns)" in err and err.count("\n") == 1, err
    assert main(["campaign", str(path), "--out", str(copy), "--resume", "--workers", "1"]) == 0
    lines = capsys.readouterr().err.splitlines()          # and the physics cell's rated-stress warning
    assert lines[0] == f"smamuscle: re-running 1 damaged or foreign chunk: {name} (wrong columns)"
    assert len(lines) == 2 and lines[1].startswith("smamuscle: warning: in 1 of 2 cells (1) the peak wire stress")
    again, first = campaigns.read_runs(copy), campaigns.read_runs(out)
    for column in first.column_names:                                      # NaN equal to NaN
        np.testing.assert_array_equal(again.column(column).to_numpy(), first.column(column).to_numpy())
    assert main(["campaign", str(path), "--out", str(copy), "--verify"]) == 0
