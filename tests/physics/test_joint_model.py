"""The joint scene (models/scene_joint.xml) against values derived by hand: the moment arm,
static torque balance against gravity, the joint limits and the hinge's fastest mode."""
import math

import mujoco
import numpy as np
import pytest

from smamuscle.physics import joint, mjcf

pytestmark = pytest.mark.physics

R = 0.005                                  # pulley radius = moment arm (m)
MASS, COM = 0.02, 0.05                     # link mass (kg) and its centre of mass from the hinge (m)
INERTIA = 1.667e-5 + MASS * COM ** 2       # about the hinge (kg m²): rod about its centre + m r_c²
G = 9.81
N = 20


@pytest.fixture(scope="module")
def built():
    model, handles = joint.build_joint_model(N)
    return model, {name: h.index(model) for name, h in handles.items()}


def _angle_dof(model):
    j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint.JOINT)
    return int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])


def test_each_wire_is_its_length_at_zero_and_the_pulley_is_the_moment_arm(built):
    """L_flexor = L − r θ and L_extensor = L + r θ over the whole range (both stay wrapped)."""
    model, index = built
    data = mujoco.MjData(model)
    qpos, _ = _angle_dof(model)
    for angle in np.radians([-25.0, -10.0, 0.0, 7.5, 25.0]):
        data.qpos[qpos] = angle
        mujoco.mj_fwdPosition(model, data)
        np.testing.assert_allclose(data.ten_length[index["flexor"].tendon_ids], 0.1 - R * angle, rtol=1e-9)
        np.testing.assert_allclose(data.ten_length[index["extensor"].tendon_ids], 0.1 + R * angle, rtol=1e-9)
    assert joint.moment_arm_m(joint.build_joint_spec(2)[0]) == R


@pytest.mark.parametrize("angle_deg", [-20.0, 0.0, 15.0])
@pytest.mark.parametrize("co_contraction_N", [0.0, 10.0])
def test_static_torque_balance_against_gravity(built, angle_deg, co_contraction_N):
    """Held at θ by (F_f − F_e) r = m g r_c cos θ the link does not accelerate, whatever
    the co-contraction F_e; each load cell reads its own bundle's pull."""
    model, index = built
    data = mujoco.MjData(model)
    qpos, dof = _angle_dof(model)
    angle = math.radians(angle_deg)
    gravity = MASS * G * COM * math.cos(angle)
    assert joint.gravity_torque_N_m(model, angle) == pytest.approx(gravity, rel=1e-9)
    flexor, extensor = co_contraction_N + gravity / R, co_contraction_N
    data.qpos[qpos] = angle
    data.ctrl[index["flexor"].actuator_ids] = flexor / N
    data.ctrl[index["extensor"].actuator_ids] = extensor / N
    mujoco.mj_forward(model, data)
    assert abs(data.qacc[dof]) < 1e-8 * flexor / (R * INERTIA)
    assert data.sensordata[index["flexor"].load_cell_adr] == pytest.approx(flexor, rel=1e-9)
    assert data.sensordata[index["extensor"].load_cell_adr] == pytest.approx(extensor, abs=1e-9)
    data.ctrl[index["flexor"].actuator_ids] *= 1.01                 # 1 % more flexor pull: it flexes
    mujoco.mj_forward(model, data)
    assert data.qacc[dof] == pytest.approx(0.01 * flexor * R / INERTIA, rel=1e-3)


@pytest.mark.parametrize("bundle, sign", [("flexor", 1.0), ("extensor", -1.0)])
def test_a_bundle_at_full_pull_stops_at_the_limit(built, bundle, sign):
    """Every wire's pull rising to the rated 1.35 N in 1 s (the datasheet's contraction
    time), then held: 0.135 N m, 14 times gravity's torque. The link runs into the ±25°
    limit (gravity helps the extensor) and stays within 1° of it, never through."""
    model, index = built
    data = mujoco.MjData(model)
    qpos, _ = _angle_dof(model)
    angles = []
    for step in range(round(2.0 / model.opt.timestep)):
        data.ctrl[index[bundle].actuator_ids] = 1.35 * min(1.0, step * model.opt.timestep)
        mujoco.mj_step(model, data)
        angles.append(data.qpos[qpos])
    angles = np.degrees(angles) * sign
    assert angles.max() < 26.0 and abs(angles[-1] - 25.0) < 0.1


def test_the_hinge_mode_on_the_wires_sets_the_stable_step(built):
    """ω² = 2 N k r² / I, k = E_A A / L per wire (austenite, the stiffest): 297 rad/s, so
    the explicit coupling is stable below 2/ω = 6.7 ms."""
    model, index = built
    k = 75e9 * math.pi / 4 * 0.1e-3 ** 2 / 0.1
    tendons = np.concatenate([index["flexor"].tendon_ids, index["extensor"].tendon_ids])
    omega = mjcf.fastest_mode_rad_s(model, k, tendons)
    assert omega == pytest.approx(math.sqrt(2 * N * k * R ** 2 / INERTIA), rel=1e-4)
    assert 296 < omega < 298


def test_bad_joint_arguments_are_explained():
    with pytest.raises(ValueError, match="shorter than the wire.s way around the pulley"):
        joint.build_joint_spec(2, wire_length_m=0.005)
    with pytest.raises(ValueError, match="wire_length_m must be a finite number > 0"):
        joint.build_joint_spec(2, wire_length_m=float("nan"))
