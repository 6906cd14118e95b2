"""A real sma-kalman recording, read back: force, counts, per-unit physics and the 3D bundle."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smamuscle import catalog
from smamuscle.simulate import simulate
from smamuscle.viz import recorder as record
from smamuscle.viz import streams
from tests.rrd import bars, read, scalars

pytestmark = pytest.mark.physics

N_STEPS = 6


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    sc = catalog.load("sma-kalman")
    path = tmp_path_factory.mktemp("rrd") / "sma.rrd"
    seen = []
    stream = streams.Stream("sma-kalman", path=path)
    recorder = record.Recorder(stream.rec, sc, 0)
    trace = simulate(sc, seed=0, n_steps=N_STEPS, observers=(
        recorder, lambda step: seen.append((step.plant.unit_signals(), step.plant.bundle_geometry()))))
    recorder.finish(trace)
    stream.close()
    return path, trace, seen, read(path)


def test_force_counts_and_broadcast_equal_the_trace(recorded):
    _, trace, _, found = recorded
    np.testing.assert_array_equal(scalars(found, "/force/measured")[:, 0], trace.y[:, 0])
    np.testing.assert_array_equal(scalars(found, "/force/reference")[:, 0], trace.y_ref)
    np.testing.assert_array_equal(bars(found, "/counts/true"), trace.counts[:, 0])
    np.testing.assert_array_equal(bars(found, "/counts/estimated"), trace.estimates[:, 0])
    for k, name in enumerate(trace.metadata["broadcast_parameters"]):
        np.testing.assert_array_equal(scalars(found, f"/broadcast/{name}")[:, 0], trace.broadcast[:, 0, k])
    period = catalog.load("sma-kalman").parameters.control_period_s
    seconds = [d.total_seconds() for d in found["/force/measured"]["rows"]["sim_time"]]
    np.testing.assert_allclose(seconds, period * np.arange(N_STEPS))
    np.testing.assert_allclose(scalars(found, "/force/predicted")[:, 0], trace.prediction[:, 0], rtol=1e-12)
    np.testing.assert_allclose(scalars(found, "/force/estimate")[:, 0], trace.estimated_output[:, 0], rtol=1e-12)
    assert found["/__properties/plant"]["static"]["output_unit"] == [["N"]]
    assert found["/__properties/parameters"]["static"]["hold_temperature_C"] == [[90.0]]


def test_per_unit_physics_and_bundle(recorded):
    _, trace, seen, found = recorded
    for key in ("temperature_C", "martensite_fraction", "tension_N"):
        np.testing.assert_allclose(scalars(found, f"/units/{key}"), [s[key][0] for s, _ in seen], rtol=1e-12)
    assert len([p for p in found if p.startswith("/units/fsm/")]) == 50
    strips = np.array(found["/bundle/wires"]["rows"]["LineStrips3D:strips"])
    np.testing.assert_allclose(strips[:, :, 1], [g["wire_end"][0] for _, g in seen], atol=1e-7)
    np.testing.assert_allclose(np.array(found["/bundle/hook"]["rows"]["Transform3D:translation"])[:, 0],
                               [g["hook_position"][0] for _, g in seen], atol=1e-7)
    assert "Boxes3D:half_sizes" in found["/bundle/anchor"]["static"]


def test_rerun_verifies_the_file(recorded):
    rerun = Path(sys.executable).parent / "rerun"
    result = subprocess.run([str(rerun), "rrd", "verify", str(recorded[0])], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_the_joint_recording_shows_the_link_both_bundles_and_their_states(tmp_path):
    """The angle against its reference, both load cells, each bundle's states under its own
    name, all 2 x 50 wires, and the pulley turning with the link (its transform the hinge's)."""
    sc = catalog.load("sma-joint-step")
    path = tmp_path / "joint.rrd"
    seen = []
    stream = streams.Stream("sma-joint-step", path=path)
    recorder = record.Recorder(stream.rec, sc, 0)
    trace = simulate(sc, seed=0, n_steps=4, observers=(
        recorder, lambda step: seen.append((step.plant.outputs(), step.plant.bundle_geometry()))))
    recorder.finish(trace)
    stream.close()
    found = read(path)
    np.testing.assert_array_equal(scalars(found, "/force/true")[:, 0], trace.y_true[:, 0])
    np.testing.assert_array_equal(scalars(found, "/outputs/angle_deg")[:, 0], trace.y_true[:, 0])
    np.testing.assert_array_equal(scalars(found, "/force/estimate")[:, 0], trace.y[:, 0])    # its view: the angle
    for name in ("flexor_N", "extensor_N"):
        np.testing.assert_array_equal(scalars(found, f"/outputs/{name}")[:, 0], [o[name][0] for o, _ in seen])
    m = len(trace.metadata["plant_states"])
    for b, bundle in enumerate(("flexor", "extensor")):
        for k, state in enumerate(trace.metadata["plant_states"]):
            np.testing.assert_array_equal(scalars(found, f"/state/true/{bundle}/{state}")[:, 0],
                                          trace.counts[:, 0, b * m + k])
        assert f"/broadcast/{bundle}/p_RC" in found and f"/state/estimated/{bundle}/C" in found
    assert len([p for p in found if p.startswith("/units/fsm/")]) == 100
    assert np.array(found["/bundle/wires"]["rows"]["LineStrips3D:strips"]).shape[1] == 100
    np.testing.assert_allclose(np.array(found["/bundle/hook"]["rows"]["Transform3D:translation"])[:, 0],
                               [g["hook_position"][0] for _, g in seen], atol=1e-7)
    assert "Cylinders3D:radii" in found["/bundle/hook/pulley"]["static"]
