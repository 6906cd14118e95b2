"""SMA bundles attached to a model written here, not from models/: names, indices, lengths
through via points and around a pulley, load cells, errors, and the bench rig rebuilt."""
import contextlib
import io
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from smamuscle.physics import attach_bundle, mjcf
from smamuscle.physics.wire import WireParams

pytestmark = pytest.mark.physics

#: a load on a vertical slide 0.1 m below a fixed site, a guide site to the side and a pulley
MODEL = """
<mujoco model="user_rig">
  <compiler angle="radian"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <worldbody>
    <site name="top" pos="0 0 0.3"/>
    <site name="guide" pos="0.05 0 0.25"/>
    <geom name="pulley" type="cylinder" pos="0 0.2 0.2" size="0.01 0.01" euler="1.5707963267948966 0 0"
          contype="0" conaffinity="0"/>
    <site name="left" pos="-0.1 0.2 0.21"/>
    <site name="right" pos="0.1 0.2 0.21"/>
    <geom name="block" type="box" pos="0 0.5 0" size="0.01 0.01 0.01" contype="0" conaffinity="0"/>
    <body name="load" pos="0 0 0.2">
      <joint name="slide" type="slide" axis="0 0 1" damping="2"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="1e-5 1e-5 1e-5"/>
      <site name="bottom" pos="0 0 0"/>
    </body>
  </worldbody>
</mujoco>
"""


def _spec() -> mujoco.MjSpec:
    return mujoco.MjSpec.from_string(MODEL)


def test_two_bundles_get_their_own_elements_indices_and_load_cells():
    spec = _spec()
    straight = attach_bundle(spec, "flexor", origin="top", insertion="bottom", n_units=3, wire_pitch_m=0.001)
    bent = attach_bundle(spec, "bent", origin="top", insertion="bottom", n_units=4, via=("guide",), fascicles=2)
    model = spec.compile()
    a, b = straight.index(model), bent.index(model)
    assert (a.n_units, b.n_units, straight.n_tendons, bent.n_tendons) == (3, 2, 3, 2)
    assert bent.fascicle_of.tolist() == [0, 0, 1, 1]
    assert model.tendon(a.tendon_ids[0]).name == "flexor/unit_000_wire" and model.nu == 5
    np.testing.assert_allclose(a.rest_length_m, 0.1, rtol=1e-12)               # straight, parallel
    np.testing.assert_allclose(b.rest_length_m, 2 * np.hypot(0.05, 0.05), rtol=1e-12)   # through the guide
    data = mujoco.MjData(model)
    data.ctrl[a.actuator_ids] = [1.0, 2.0, 3.0]
    data.ctrl[b.actuator_ids] = [0.5, 1.5]
    mujoco.mj_forward(model, data)
    # each load cell reads its own bundle's pull along its first segment, whatever the other does
    assert data.sensordata[a.load_cell_adr] == pytest.approx(6.0, rel=1e-12)
    assert data.sensordata[b.load_cell_adr] == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_allclose(data.sensordata[a.load_cell_adr - 2:a.load_cell_adr], 0.0, atol=1e-12)
    # the load: the straight bundle pulls 6 N up, the bent one 2 N · cos 45° up the slide
    np.testing.assert_allclose(data.qfrc_actuator[0], 6.0 + 2.0 / np.sqrt(2), rtol=1e-12)
    # the grid: three tendons 1 mm apart across the bundle, their ends on a line parallel to it
    origins = data.site_xpos[a.origin_site_ids]
    np.testing.assert_allclose(origins - data.site_xpos[a.insertion_site_ids], [[0, 0, 0.1]] * 3, atol=1e-15)
    assert np.ptp(origins[:, 0]) == pytest.approx(0.001) and np.ptp(origins[:, 1]) == pytest.approx(0.001)
    assert np.ptp(origins[:, 2]) == 0.0


def test_a_wire_around_a_pulley_is_two_tangents_and_an_arc():
    """Sites d = 0.1 m either side of a cylinder of r = 10 mm: above its top the wire runs
    straight (2 d = 0.2 m); at the axis height it wraps, two tangents of √(d² − r²) and the
    arc between them, 2 r arcsin(r/d)."""
    spec = _spec()
    spec.site("left").pos[2] = spec.site("right").pos[2] = 0.215
    over = attach_bundle(spec, "over", origin="left", insertion="right", n_units=1, via=("pulley",))
    assert over.index(spec.compile()).rest_length_m[0] == pytest.approx(0.2, rel=1e-12)
    spec = _spec()
    spec.site("left").pos[2] = spec.site("right").pos[2] = 0.2
    around = attach_bundle(spec, "around", origin="left", insertion="right", n_units=1, via=("pulley",))
    d, r = 0.1, 0.01
    length = around.index(spec.compile()).rest_length_m[0]
    assert length == pytest.approx(2 * np.sqrt(d ** 2 - r ** 2) + 2 * r * np.arcsin(r / d), rel=1e-9)


def test_the_wire_sets_the_drawn_width_and_travels_with_the_handle():
    thick = WireParams().replace(diameter_m=0.25e-3)
    spec = _spec()
    handle = attach_bundle(spec, "thick", origin="top", insertion="bottom", n_units=2, wire=thick)
    model = spec.compile()
    assert handle.wire is thick
    assert model.tendon_width[handle.index(model).tendon_ids[0]] == pytest.approx(mjcf.RENDER_WIDTH_FACTOR * 0.125e-3)
    default = attach_bundle(_spec(), "d", origin="top", insertion="bottom", n_units=1).wire
    assert default.as_dict() == WireParams().as_dict()


@pytest.mark.parametrize("kwargs, message", [
    ({"origin": "nowhere"}, "origin 'nowhere' is not a site of the model"),
    ({"insertion": "pulley"}, "insertion 'pulley' is not a site"),
    ({"via": ("block",)}, "neither a site nor a sphere or cylinder geom"),
    ({"n_units": 0}, "n_units must be an integer >= 1"),
    ({"fascicles": 5}, "fascicles must be an integer from 1 to n_units=4"),
    ({"via": ("guide",), "wire_pitch_m": 0.001}, "straight bundles only"),
    ({"name": "two words"}, "bundle name must be a word"),
])
def test_bad_arguments_name_the_problem(kwargs, message):
    settings = {"name": "b", "origin": "top", "insertion": "bottom", "n_units": 4, **kwargs}
    name = settings.pop("name")
    with pytest.raises(ValueError, match=message):
        attach_bundle(_spec(), name, **settings)


def test_a_bundle_name_is_used_once():
    spec = _spec()
    attach_bundle(spec, "twice", origin="top", insertion="bottom", n_units=1)
    with pytest.raises(ValueError, match="already has a bundle named 'twice'"):
        attach_bundle(spec, "twice", origin="top", insertion="bottom", n_units=1)


ISOTONIC_BY_HAND = """
<mujoco model="by_hand">
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="plate" pos="0 0 0.4">
      <geom type="box" size="0.008 0.008 0.0015" pos="0 0 0.0015" density="2700" contype="0" conaffinity="0"/>
      <site name="o" pos="0 0 0"/>
    </body>
    <body name="weight" pos="0 0 0.3">
      <joint name="lift" type="slide" axis="0 0 1" limited="true" range="-0.01 0.01" damping="200"/>
      <inertial pos="0 0 -0.03" mass="3" diaginertia="1e-3 1e-3 5e-4"/>
      <body name="end"><site name="i" pos="0 0 0"/></body>
    </body>
  </worldbody>
</mujoco>
"""


def test_a_bundle_attached_by_hand_moves_like_the_built_in_isotonic_scene():
    """The isotonic rig written out here (3 kg on a 200 N s/m slide, 50 wires of 0.1 m)
    against the one built from models/: the same pull gives the same lift, step for step."""
    spec = mujoco.MjSpec.from_string(ISOTONIC_BY_HAND)
    handle = attach_bundle(spec, "mine", origin="o", insertion="i", n_units=50, wire_pitch_m=0.002)
    mine = spec.compile()
    built = mjcf.build_model("isotonic", 50)
    lifts = []
    for model, index in ((mine, handle.index(mine)), (built, mjcf.BundleIndex.from_model(built))):
        np.testing.assert_allclose(index.rest_length_m, 0.1, rtol=1e-12)
        data = mujoco.MjData(model)
        lift = []
        for step in range(300):
            data.ctrl[index.actuator_ids] = 0.8 + 0.2 * np.sin(step / 30.0)      # 40 N ± 10 N on 29.4 N
            mujoco.mj_step(model, data)
            lift.append(data.qpos[index.load_qpos_adr])
        lifts.append(np.array(lift))
        assert data.sensordata[index.load_cell_adr] == pytest.approx(data.ctrl[index.actuator_ids].sum(), rel=1e-12)
    np.testing.assert_allclose(lifts[0], lifts[1], rtol=1e-12, atol=1e-15)
    assert lifts[0][-1] > 1e-3                                                  # it lifted


def test_the_example_in_models_readme_runs_and_prints_the_pull():
    readme = (Path(__file__).resolve().parents[2] / "models" / "README.md").read_text()
    example = next(b for b in re.findall(r"```python\n(.*?)```", readme, re.S) if "attach_bundle(" in b)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(example, "models/README.md", "exec"), {})
    assert float(printed.getvalue()) == pytest.approx(20.0, rel=1e-12)


def test_a_bundle_that_cannot_be_attached_leaves_the_model_as_it_was():
    """The origin on the insertion itself: refused, and nothing of it stays in the spec."""
    spec = _spec()
    before = spec.to_xml()
    with pytest.raises(ValueError, match="need a length|coincide"):
        attach_bundle(spec, "nil", origin="top", insertion="top", n_units=2)
    assert spec.to_xml() == before
    with pytest.raises(ValueError, match="side site 'nowhere' is not a site .* the side of the wrapping geom"):
        attach_bundle(spec, "lost", origin="left", insertion="right", n_units=1, via=(("pulley", "nowhere"),))
    assert spec.to_xml() == before


def test_the_physics_plant_heats_a_bundle_in_a_model_written_here():
    """A 1 kg load hanging 0.1 m below a fixed site on 20 wires (0.49 N each, 62 MPa: the
    bias stretches and orients them): heated, they lift it by most of their ~4 % stroke;
    the load cell reads the weight at rest."""
    from smamuscle import markov
    from smamuscle.physics.bundle import UserScene
    from smamuscle.physics.plant import PhysicsPlant, Rig
    from smamuscle.plant import run_seeds

    spec = mujoco.MjSpec.from_string(MODEL)
    spec.body("load").mass = 1.0
    spec.joint("slide").damping[0] = 80.0
    muscle = attach_bundle(spec, "lifter", origin="top", insertion="bottom", n_units=20)
    scene = UserScene.of(spec, muscle)
    assert scene == UserScene.of(spec, muscle)                      # a scene is its model
    spec.body("load").mass = 1.5
    assert scene != UserScene.of(spec, muscle)                      # ... and keeps its own copy
    spec.body("load").mass = 1.0
    rig = Rig(scene, "force", control_period_s=0.5, physics_step_s=0.001)
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=20, rig=rig, n_threads=1)
    assert plant.bundle.bias_tension_N == pytest.approx(9.81 / 20, rel=1e-6)
    plant.reset(run_seeds(0, [0]))
    rest = plant.period_data("qpos")[0, 0]
    for _ in range(6):
        plant.advance(np.array([[1.0, 0.0]]))                       # two-state: every unit contracts
    lift = plant.period_data("qpos")[0, 0] - rest
    assert 2e-3 < lift < 4.5e-3, lift
    np.testing.assert_allclose(plant.outputs()["lifter_N"], 9.81, rtol=2e-3)
    with pytest.raises(ValueError, match="output 'angle' needs a jointpos sensor named 'joint_angle'"):
        PhysicsPlant(agent_model=markov.two_state(), n_units=20, rig=Rig(scene, "angle", control_period_s=0.5,
                                                                         physics_step_s=0.001))
