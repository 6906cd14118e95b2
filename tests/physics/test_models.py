"""The MJCF muscle and its three rigs: compile, name, step cleanly, balance statically.

Wire tensions here come from a linear spring law T = k * max(0, l - l0) evaluated in
NumPy every physics step (the plant's explicit coupling), with k = E A / L for the
stiffest phase (austenite, E = 75 GPa, d = 0.1 mm, L = 0.1 m: 5.89 kN/m per wire).
"""
import mujoco
import numpy as np
import pytest
from mujoco import batch

from smamuscle.physics import mjcf

pytestmark = pytest.mark.physics

GRAVITY = 9.81
K_AUSTENITE = 75e9 * np.pi * 0.1e-3 ** 2 / 4 / 0.1    # N/m per wire
K_MARTENSITE = 28e9 * np.pi * 0.1e-3 ** 2 / 4 / 0.1


def assert_no_warnings(data):
    counts = {mujoco.mjtWarning(i).name: data.warning[i].number
              for i in range(mujoco.mjtWarning.mjNWARNING.value)}
    assert not any(counts.values()), {k: v for k, v in counts.items() if v}


def spring_step(model, data, index, rest_length, stiffness):
    """One physics step with the tension computed from the CURRENT wire lengths:
    mj_step1 (positions, velocities, ten_length), tension -> ctrl, mj_step2."""
    mujoco.mj_step1(model, data)
    stretch = data.ten_length[index.tendon_ids] - rest_length
    data.ctrl[index.actuator_ids] = stiffness * np.maximum(stretch, 0.0)
    mujoco.mj_step2(model, data)


def settle(scene, n_units, rest_length, stiffness, seconds=2.0, timestep_s=None):
    model = mjcf.build_model(scene, n_units, timestep_s=timestep_s)
    data = mujoco.MjData(model)
    index = mjcf.BundleIndex.from_model(model)
    for _ in range(round(seconds / model.opt.timestep)):
        spring_step(model, data, index, rest_length, stiffness)
    assert_no_warnings(data)
    return model, data, index


@pytest.mark.parametrize("n_units", [1, 7, 50])
@pytest.mark.parametrize("scene", mjcf.SCENES)
def test_scene_compiles_with_every_element_named(scene, n_units):
    model = mjcf.build_model(scene, n_units)
    index = mjcf.BundleIndex.from_model(model)
    assert index.n_units == model.nu == model.ntendon == n_units
    np.testing.assert_allclose(index.rest_length_m, 0.1, rtol=1e-12)
    kinds = {"body": model.nbody, "geom": model.ngeom, "site": model.nsite,
             "joint": model.njnt, "tendon": model.ntendon, "actuator": model.nu,
             "sensor": model.nsensor, "camera": model.ncam, "light": model.nlight}
    for kind, count in kinds.items():
        names = [getattr(model, kind)(i).name for i in range(count)]
        assert all(names), f"unnamed {kind} in {scene}: {names}"
        assert len(set(names)) == count
    assert model.actuator(index.actuator_ids[0]).name == "muscle/unit_000_act"
    assert model.tendon(index.tendon_ids[-1]).name == f"muscle/unit_{n_units - 1:03d}_wire"
    for ids in (index.actuator_ids, index.tendon_ids, index.length_sensor_adr,
                index.force_sensor_adr):
        assert np.array_equal(ids, np.arange(ids[0], ids[0] + n_units))   # contiguous
    assert (index.load_joint_id >= 0) == (scene != "isometric")


@pytest.mark.parametrize("n_units", [1, 7, 50])
@pytest.mark.parametrize("scene", mjcf.SCENES)
def test_random_tensions_step_without_warnings(scene, n_units):
    model = mjcf.build_model(scene, n_units)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(20090610 + n_units)
    for step in range(round(3.0 / model.opt.timestep)):
        if step % 20 == 0:
            data.ctrl[:] = rng.uniform(0.0, 2.0, size=model.nu)
        mujoco.mj_step(model, data)
    assert_no_warnings(data)
    for field in (data.qpos, data.qvel, data.qacc, data.sensordata, data.ten_length):
        assert np.isfinite(field).all()


def test_positive_ctrl_pulls_the_plates_together():
    model = mjcf.build_model("isotonic", 1)
    data = mujoco.MjData(model)
    index = mjcf.BundleIndex.from_model(model)
    data.ctrl[:] = 2.0                       # > 0.589 N weight of the 60 g load
    for _ in range(50):
        mujoco.mj_step(model, data)
    assert data.qpos[index.load_qpos_adr] > 0
    assert data.ten_length[index.tendon_ids[0]] < index.rest_length_m[0]
    assert data.sensordata[index.force_sensor_adr[0]] == 2.0
    assert data.sensordata[index.load_cell_adr] == pytest.approx(2.0, rel=1e-12)


def test_isometric_load_cell_reads_sum_of_tensions():
    model = mjcf.build_model("isometric", 50)
    data = mujoco.MjData(model)
    index = mjcf.BundleIndex.from_model(model)
    tensions = np.random.default_rng(7).uniform(0.0, 2.0, size=50)
    data.ctrl[index.actuator_ids] = tensions
    for _ in range(100):
        mujoco.mj_step(model, data)
    load_cell = data.sensordata[index.load_cell_adr - 2: index.load_cell_adr + 1]
    np.testing.assert_allclose(load_cell[2], tensions.sum(), rtol=1e-12)
    np.testing.assert_allclose(load_cell[:2], 0.0, atol=1e-12)
    np.testing.assert_array_equal(data.sensordata[index.force_sensor_adr], tensions)
    np.testing.assert_allclose(data.sensordata[index.length_sensor_adr], 0.1, rtol=1e-12)


@pytest.mark.parametrize("stiffness", [K_MARTENSITE, K_AUSTENITE])
def test_isotonic_wires_hold_the_weight_at_rest(stiffness):
    model, data, index = settle("isotonic", 50, 0.1, stiffness)
    weight = model.body_subtreemass[index.load_body_id] * GRAVITY
    assert weight == pytest.approx(50 * 0.06 * GRAVITY)
    assert data.nefc == 0                                 # the wires hold it, not a limit
    assert abs(data.qvel[index.load_dof_adr]) < 1e-9
    np.testing.assert_allclose(data.sensordata[index.load_cell_adr], weight, rtol=1e-9)
    np.testing.assert_allclose(data.ctrl.sum(), weight, rtol=1e-9)
    np.testing.assert_allclose(data.qpos[index.load_qpos_adr], -weight / (50 * stiffness),
                               rtol=1e-6)


@pytest.mark.parametrize("timestep_s", [0.002, 0.004])
def test_explicit_coupling_has_stability_margin(timestep_s):
    """omega dt = 0.31 at the default 1 ms; the coupling still settles at 2-4x that."""
    model, data, index = settle("isotonic", 50, 0.1, K_AUSTENITE, timestep_s=timestep_s)
    np.testing.assert_allclose(data.sensordata[index.load_cell_adr],
                               model.body_subtreemass[index.load_body_id] * GRAVITY, rtol=1e-9)


@pytest.mark.parametrize("contraction", [0.0, 0.04])
def test_spring_bias_force_shows_in_load_cell(contraction):
    """The bias spring: 0.55 N per unit at the reference, 200 N/m per unit."""
    n_units = 50
    rest = 0.1 * (1.0 - contraction)
    model, data, index = settle("spring", n_units, rest, K_MARTENSITE)
    spring_k, spring_ref = 200.0 * n_units, -0.00275
    assert model.jnt_stiffness[index.load_joint_id] == pytest.approx(spring_k)
    assert model.qpos_spring[index.load_qpos_adr] == pytest.approx(spring_ref)
    # q = slide position (+ toward the plate), wire length 0.1 - q. Balance:
    # wires N k_w (0.1 - q - rest) = spring k_s (q - q_ref).
    wires_k = n_units * K_MARTENSITE
    q = (wires_k * (0.1 - rest) + spring_k * spring_ref) / (wires_k + spring_k)
    spring_force = spring_k * (q - spring_ref)
    assert data.nefc == 0
    np.testing.assert_allclose(data.qpos[index.load_qpos_adr], q, rtol=1e-9)
    np.testing.assert_allclose(data.sensordata[index.load_cell_adr], spring_force, rtol=1e-9)
    preload = spring_k * (0.0 - spring_ref)
    assert preload == pytest.approx(0.55 * n_units)
    if contraction:   # a 4 % shorter (hot) wire works against 1.35 N per unit
        assert spring_k * (0.004 - spring_ref) == pytest.approx(1.35 * n_units)
        assert data.sensordata[index.load_cell_adr] > preload


@pytest.mark.parametrize("persistent", [False, True])
def test_batch_recipe_matches_serial_stepping(persistent):
    """Batch.step(stage=mjSTAGE_VEL) makes ten_length current, so a loop on bound views
    reproduces the serial mj_step1 / ctrl / mj_step2 loop bit for bit (the recipe the
    physics plant uses; see models/README.md)."""
    model = mjcf.build_model("isotonic", 50)
    index = mjcf.BundleIndex.from_model(model)
    rest = 0.1 - np.array([[0.0], [0.001], [0.002], [0.004]])     # per-sim rest lengths
    nsim, n_steps = len(rest), 300
    sims = batch.Batch(model, nsim=nsim, nthread=2, persistent=persistent)
    ctrl, ten_length = sims.bind("ctrl"), sims.bind("ten_length")
    sensordata, qpos = sims.bind("sensordata"), sims.bind("qpos")
    sims.reset()                                  # runs mj_forward: ten_length valid now
    for _ in range(n_steps):
        stretch = ten_length[:, index.tendon_ids] - rest
        ctrl[:, index.actuator_ids] = K_AUSTENITE * np.maximum(stretch, 0.0)
        sims.step(stage=mujoco.mjtStage.mjSTAGE_VEL)
    assert not sims.warning[:, :, 1].any()
    for sim in range(nsim):
        data = mujoco.MjData(model)
        for _ in range(n_steps):
            spring_step(model, data, index, rest[sim], K_AUSTENITE)
        # The load cell (an acceleration-stage sensor) is that of the step just taken.
        assert sensordata[sim, index.load_cell_adr] == data.sensordata[index.load_cell_adr]
        mujoco.mj_forward(model, data)            # position sensors at the final state
        assert np.array_equal(qpos[sim], data.qpos)
        assert np.array_equal(ten_length[sim], data.ten_length)
        assert np.array_equal(sensordata[sim, index.length_sensor_adr],
                              data.sensordata[index.length_sensor_adr])


def test_wire_length_and_pitch_parameters():
    model = mjcf.build_model("isotonic", 9, wire_length_m=0.05, wire_pitch_m=0.003)
    index = mjcf.BundleIndex.from_model(model)
    np.testing.assert_allclose(index.rest_length_m, 0.05, rtol=1e-12)
    np.testing.assert_allclose(model.jnt_range[index.load_joint_id], [-0.005, 0.005])
    anchors = np.array([model.site(f"muscle/unit_{k:03d}_origin").pos for k in range(9)])
    hooks = np.array([model.site(f"muscle/unit_{k:03d}_insertion").pos for k in range(9)])
    np.testing.assert_array_equal(anchors[:, :2], hooks[:, :2])      # parallel wires
    np.testing.assert_allclose(sorted(set(anchors[:, 0].round(9))), [-0.003, 0.0, 0.003])


def test_generated_spec_round_trips_through_xml():
    spec = mjcf.build_spec("spring", 7)
    model = spec.compile()
    again = mujoco.MjSpec.from_string(spec.to_xml()).compile()
    assert (again.nu, again.ntendon, again.nsensor) == (model.nu, model.ntendon, model.nsensor)
    np.testing.assert_array_equal(again.tendon_length0, model.tendon_length0)


def test_models_ship_with_the_package():
    folder = mjcf.models_dir()
    for name in ["README.md", "scene_joint.xml"] + [f"scene_{s}.xml" for s in mjcf.SCENES]:
        assert (folder / name).is_file(), name


@pytest.mark.parametrize("kwargs, message", [
    ({"scene": "isokinetic"}, "isometric, isotonic, spring"),
    ({"n_units": 0}, "n_units"),
    ({"n_units": 2.5}, "n_units"),
    ({"n_units": True}, "n_units"),
    ({"wire_length_m": 0.0}, "wire_length_m"),
    ({"wire_length_m": float("nan")}, "wire_length_m"),
    ({"timestep_s": -1e-3}, "timestep_s"),
    ({"scene": "isometric", "load_mass_kg": 3.0}, "load_mass_kg"),
])
def test_invalid_arguments_are_explained(kwargs, message):
    with pytest.raises(ValueError, match=message):
        mjcf.build_spec(**kwargs)


def test_load_mass_override():
    model = mjcf.build_model("isotonic", 50, load_mass_kg=2.5)
    index = mjcf.BundleIndex.from_model(model)
    assert model.body_mass[index.load_body_id] == pytest.approx(2.5)
    assert model.dof_damping[index.load_dof_adr] == pytest.approx(4.0 * 50)
