"""The physics plant on the joint: two bundles, each with its own units, streams and
broadcast, moving a link; checked against torques derived by hand and the SMA's hysteresis."""
import dataclasses
import math

import mujoco
import numpy as np
import pytest

from smamuscle import markov
from smamuscle.physics.faults import FaultSchedule
from smamuscle.physics.plant import PhysicsPlant, Rig
from smamuscle.plant import run_seeds

pytestmark = pytest.mark.physics

R, MASS, COM, G = 0.005, 0.02, 0.05, 9.81          # models/scene_joint.xml
RIG = Rig("joint", "angle", control_period_s=0.4, physics_step_s=0.002)
FLEX, EXTEND, REST = [1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]   # two-state: (p_c, p_r) each


def _plant(n_units=20, **settings):
    return PhysicsPlant(agent_model=markov.two_state(), n_units=n_units, rig=RIG, n_threads=1, **settings)


def _drive(plant, schedule, runs=(0, 1)):
    plant.reset(run_seeds(0, runs))
    outputs = []
    for broadcast in schedule:
        plant.advance(np.tile(broadcast, (len(runs), 1)))
        outputs.append(plant.outputs())
    return outputs


@pytest.fixture(scope="module")
def cycle():
    """Flex 8 periods, rest 8, extend 8, rest 8."""
    plant = _plant()
    return plant, _drive(plant, [FLEX] * 8 + [REST] * 8 + [EXTEND] * 8 + [REST] * 8)


def test_a_heated_bundle_turns_the_joint_its_way_and_the_turn_stays_when_it_cools(cycle):
    """Flexor heated: the link flexes by most of the 2 % the flexor recovers (23°), against
    the cold extensor it stretches; cooled, the flexor's martensite is oriented back only by
    a stress it does not get, so the angle stays (the SMA's hysteresis): the extensor must be
    heated to bring the link back."""
    _, outputs = cycle
    angle = np.array([o["angle_deg"] for o in outputs])          # (periods, runs)
    assert np.all(angle[7] > 15.0) and np.all(angle[15] > 15.0) and np.all(angle[15] < angle[7])
    assert np.all(angle[23] < -15.0) and np.all(angle[31] < -15.0)
    assert np.all(np.abs(angle) < 25.0)                          # short of the limits


def test_at_rest_the_two_pulls_balance_gravity(cycle):
    """(F_flexor − F_extensor) r = m g r_c cos θ at the end of every hold (the link at rest)."""
    _, outputs = cycle
    for period in (7, 15, 23, 31):
        o = outputs[period]
        torque = (o["flexor_N"] - o["extensor_N"]) * R
        np.testing.assert_allclose(torque, MASS * G * COM * np.cos(np.radians(o["angle_deg"])), rtol=0.02)


def test_each_bundle_has_its_own_units_streams_and_broadcast():
    plant = _plant(n_units=30)
    plant.reset(run_seeds(4, [0, 1, 2]))
    for _ in range(3):
        plant.advance(np.tile([0.5, 0.5, 0.5, 0.5], (3, 1)))
    states = plant.unit_states()
    assert states.shape == (3, 60) and plant.counts().shape == (3, 4)
    assert not np.array_equal(states[:, :30], states[:, 30:])                  # not one stream twice
    np.testing.assert_array_equal(plant.counts().reshape(3, 2, 2).sum(axis=2), 30)
    plant.advance(np.tile([1.0, 0.0, 0.0, 1.0], (3, 1)))                        # flexor only
    assert plant.unit_states()[:, :30].all() and not plant.unit_states()[:, 30:].any()
    alone = _plant(n_units=30)                                                  # a run alone: the same run
    alone.reset(run_seeds(4, [2]))
    for broadcast in [[0.5] * 4] * 3 + [[1.0, 0.0, 0.0, 1.0]]:
        alone.advance(np.array([broadcast]))
    np.testing.assert_array_equal(alone.unit_states()[0], plant.unit_states()[2])
    np.testing.assert_array_equal(alone.outputs()["angle_deg"], plant.outputs()["angle_deg"][2:])


def test_faults_strike_each_bundle():
    plant = _plant(n_units=4, faults=FaultSchedule(dead_fraction=0.5, stuck_on_fraction=0.25))
    _drive(plant, [REST] * 3, runs=(0,))
    tension, temperature = plant.tension_N[0], plant.sma_state.temperature_K[0] - 273.15
    assert np.all(tension[[0, 1, 4, 5]] == 0.0) and np.all(tension[[3, 7]] > 1.0)    # broken; stuck on, pulling
    assert np.all(temperature[[3, 7]] > 60.0) and np.all(temperature[[0, 1, 2, 4, 5, 6]] < 30.0)


def test_the_step_guard_covers_the_hinge():
    """2/ω of the link on austenite wires: 6.7 ms at N = 20, half as long at N = 80 (ω ∝ √N)."""
    assert _plant().bundle.stable_step_s == pytest.approx(6.73e-3, rel=2e-3)
    assert _plant(n_units=80).bundle.stable_step_s == pytest.approx(6.73e-3 / 2, rel=2e-3)
    with pytest.raises(ValueError, match=r"past the stable limit 3\.3\d ms of scene 'joint'"):
        PhysicsPlant(agent_model=markov.two_state(), n_units=80,
                     rig=Rig("joint", "angle", control_period_s=0.4, physics_step_s=0.004))
    with pytest.raises(ValueError, match="output 'angle' is the joint scene's"):
        Rig("joint", "force")
    assert math.isclose(RIG.n_sub, 200)


def test_the_return_spring_pulls_the_link_to_0_and_the_step_guard_counts_it():
    """The hinge's spring: MuJoCo's passive torque −k θ, read back by the controller's limb; ω² =
    (K_wires + k) / I, so a spring as stiff as the N = 20 austenite wires, K = r² · 40 · E_A A / L
    = 0.005² · 40 · 75 GPa · π (50 µm)² / 0.1 m = 5.89 N m/rad, shortens 2/ω by √2."""
    from smamuscle.physics.bundle import BundleGeometry
    from smamuscle.physics.rigs import limb_of
    from smamuscle.physics.wire import WireParams

    k = 0.005 ** 2 * 40 * 75e9 * np.pi * 50e-6 ** 2 / 0.1
    plant = PhysicsPlant(agent_model=markov.two_state(), n_units=20, n_threads=1,
                         rig=dataclasses.replace(RIG, joint_spring_N_m_per_rad=k))
    model = plant.bundle.model
    data = mujoco.MjData(model)
    for angle in (-0.3, 0.1, 0.4):
        data.qpos[0] = angle
        mujoco.mj_forward(model, data)
        assert data.qfrc_passive[0] == pytest.approx(-k * angle, rel=1e-12)
    assert limb_of(model).spring_N_m_per_rad == k and limb_of(_plant().bundle.model).spring_N_m_per_rad == 0.0
    assert plant.bundle.stable_step_s == pytest.approx(6.73e-3 / math.sqrt(2), rel=2e-3)
    for scene, spring, problem in (("joint", -1.0, ">= 0"), ("isotonic", 1.0, "0 but on the joint scene")):
        with pytest.raises(ValueError, match=problem):
            Rig(scene, "angle" if scene == "joint" else "position", joint_spring_N_m_per_rad=spring)
    with pytest.raises(ValueError, match="joint_spring_N_m_per_rad is the built-in joint's; spring has none"):
        BundleGeometry.build("spring", WireParams(), 2, physics_step_s=0.005, joint_spring_N_m_per_rad=1.0)
    # the installed strain likewise: the joint's own, and within (0, 4 %]
    for scene, pre, problem in (("joint", 0.05, r"\(0, 0.04\]"), ("joint", 0.0, r"\(0, 0.04\]"),
                                ("isotonic", 0.01, "the default 0.02 but on the joint scene")):
        with pytest.raises(ValueError, match=problem):
            Rig(scene, "angle" if scene == "joint" else "position", joint_pre_strain=pre)
    with pytest.raises(ValueError, match="joint_pre_strain is the built-in joint's; spring has none"):
        BundleGeometry.build("spring", WireParams(), 2, physics_step_s=0.005, joint_pre_strain=0.01)
    # the calibration's key (Rig.as_dict) names the spring only where there is one: every key before it stays
    assert "joint_spring_N_m_per_rad" not in RIG.as_dict()
    assert plant.rig.as_dict() == {**RIG.as_dict(), "joint_spring_N_m_per_rad": k}


def test_a_broadcast_of_the_wrong_width_is_refused_by_name():
    plant = _plant(n_units=2)
    plant.reset(run_seeds(0, [0]))
    wrong = r"\(1, 4\): 2 parameters .* bundles \('flexor', 'extensor'\), got shape \(1, 2\)"
    with pytest.raises(ValueError, match=wrong):
        plant.advance(np.array([[1.0, 0.0]]))
    bench = PhysicsPlant(agent_model=markov.two_state(), n_units=2, rig=Rig(control_period_s=0.1))
    bench.reset(run_seeds(0, [0]))
    with pytest.raises(ValueError, match=r"must be \(runs, bundles · parameters\) = \(1, 2\)"):
        bench.advance(np.array([[1.0, 0.0, 0.0, 1.0]]))      # once silently cut to its first two columns
    static = plant.bundle_static()             # the joint is drawn: its upper arm, the link's box, the pulley
    assert static["pulley_radius_m"] == R and static["hook_box_half_size"][0] == pytest.approx(0.046 + 0.004)
    np.testing.assert_allclose(static["hook_box_center"], [0.054, 0.0, 0.0], atol=1e-12)


def test_energy_over_a_flex_and_extend_cycle_balances():
    """The wires' work on the link, ∫ −Σ T_i dL_i/dt dt, equals the hinge damping's
    dissipation ∫ b θ̇² dt plus the change of the link's energy (kinetic + gravity), over
    flexing 2 s, extending 2 s and resting 2 s, stepped here with the plant's own parts:
    the geometry and the pure wire kernel between mj_step1 and mj_step2 (trapezoidal
    power; the residual is the time step's, measured 0.5 % of the dissipation)."""
    import mujoco

    from smamuscle.physics.bundle import BundleGeometry
    from smamuscle.physics.plant import wire_step
    from smamuscle.physics.wire import WireParams

    n, dt = 10, 0.002
    geometry = BundleGeometry.build("joint", WireParams(), n, physics_step_s=dt)
    model = geometry.model
    model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    data = mujoco.MjData(model)
    params = geometry.wire.replace(length_m=np.full((1, 2 * n), float(np.mean(geometry.wire.length_m))))
    state, tension = geometry.installed(params)
    rig = Rig("joint", "angle", control_period_s=0.4, physics_step_s=dt)
    data.ctrl[geometry.actuator_ids] = geometry.tendon_tension(tension)[0]
    mujoco.mj_forward(model, data)
    start, work, dissipated, damping = data.energy.sum(), 0.0, 0.0, model.dof_damping[0]
    flexor = np.r_[np.ones(n, bool), np.zeros(n, bool)][None]
    angles = []
    for heater in [flexor] * 1000 + [~flexor] * 1000 + [np.zeros_like(flexor)] * 1000:
        mujoco.mj_step1(model, data)
        strain = geometry.strain(data.ten_length[geometry.tendon_ids][None], params)
        _, state, tension = wire_step(params, state, heater, strain, rig)
        pull = geometry.tendon_tension(tension)[0]
        data.ctrl[geometry.actuator_ids] = pull
        before, spin = data.ten_velocity[geometry.tendon_ids].copy(), data.qvel[0]
        mujoco.mj_step2(model, data)
        work -= pull @ (before + data.ten_velocity[geometry.tendon_ids]) / 2 * dt
        dissipated += damping * ((spin + data.qvel[0]) / 2) ** 2 * dt
        angles.append(math.degrees(data.qpos[0]))
    mujoco.mj_forward(model, data)
    change = data.energy.sum() - start
    assert max(angles) > 15.0 and min(angles) < -15.0 and max(map(abs, angles)) < 25.0   # never at a limit
    assert change == pytest.approx(-MASS * G * COM * math.sin(math.radians(-angles[-1])), rel=1e-3)
    assert abs(work - dissipated - change) < 0.02 * dissipated


def test_the_joint_as_a_user_scene_runs_like_the_built_in_joint():
    """The joint's bundles attached by the user's route (attach_bundle, UserScene) give the
    built-in joint scene's plant, step for step and bit for bit."""
    from smamuscle.physics import joint
    from smamuscle.physics.bundle import UserScene
    from smamuscle.physics.wire import WireParams

    spec, handles = joint.build_joint_spec(6, fascicles=1)          # the built-in joint's one tendon a bundle
    scene = UserScene.of(spec, handles["flexor"], handles["extensor"], name="my joint")
    wire = WireParams().replace(pre_strain=joint.INSTALLED_STRAIN)      # what the built-in joint installs
    mine = PhysicsPlant(agent_model=markov.two_state(), n_units=6, n_threads=1,
                        rig=Rig(scene, "force", wire=wire, control_period_s=0.4, physics_step_s=0.002))
    built = _plant(n_units=6)
    schedule = [FLEX] * 4 + [EXTEND] * 4 + [[0.5, 0.5, 0.5, 0.5]] * 3
    for a, b in zip(_drive(mine, schedule), _drive(built, schedule)):
        for name in ("angle_deg", "flexor_N", "extensor_N"):
            np.testing.assert_array_equal(a[name], b[name])
    np.testing.assert_array_equal(mine.true_output(), mine.outputs()["flexor_N"])
    assert "my joint" in str(mine.rig.as_dict()["scene"]) and len(mine.rig.as_dict()["scene"]["sha256"]) == 64
    angle = PhysicsPlant(agent_model=markov.two_state(), n_units=6, n_threads=1,
                         rig=Rig(scene, "angle", wire=wire, control_period_s=0.4, physics_step_s=0.002))
    _drive(angle, schedule[:2])
    np.testing.assert_array_equal(angle.true_output(), angle.outputs()["angle_deg"])
    with pytest.raises(ValueError, match="a user scene's output is its first bundle's load cell"):
        Rig(scene, "position")
    spec, handles = joint.build_joint_spec(6)                       # a tendon per wire
    per_wire = UserScene.of(spec, handles["flexor"], handles["extensor"], name="per wire")
    with pytest.raises(ValueError, match="each bundle has 6 tendons: n_units=4 wires must be at least"):
        PhysicsPlant(agent_model=markov.two_state(), n_units=4, rig=Rig(per_wire, "force", control_period_s=0.4,
                                                                         physics_step_s=0.002))


def test_one_tendon_a_bundle_carries_the_joints_wires_as_a_tendon_each_does():
    """The joint's wires share one path, so by default each bundle is one MuJoCo tendon; a
    tendon per wire moves the link the same, to rounding, while a random half of the units
    switch every period."""
    lumped, per_wire = _plant(), _plant(fascicles=20)
    assert lumped.bundle.n_tendons == 2 and per_wire.bundle.n_tendons == 40
    half = [[0.5, 0.5, 0.5, 0.5]] * 6
    for a, b in zip(_drive(lumped, [FLEX] * 3 + half), _drive(per_wire, [FLEX] * 3 + half)):
        np.testing.assert_allclose(a["angle_deg"], b["angle_deg"], rtol=0, atol=1e-9)
        for name in ("flexor_N", "extensor_N"):
            np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-9)


def test_the_flexors_load_cell_does_not_tell_how_many_units_pull():
    """Why the joint controller commands counts (docs/design.md): heated against the cold
    extensor, 5 of 20 flexor units and all 20 pull with nearly the same force, the
    extensor's detwinning plateau plus the link's weight over r, yet turn the link
    differently; the one unit drawn at p = 0.1 barely moves it."""
    plant = _plant()
    plant.reset(run_seeds(0, [0, 1, 2]))
    p_contract = np.array([2 / 20, 5 / 20, 1.0])
    for period in range(8):                       # one draw of the count, then held
        heat = p_contract if period == 0 else np.zeros(3)
        plant.advance(np.column_stack([heat, np.zeros(3), np.zeros(3), np.ones(3)]))
    contracted = plant.counts()[:, 1]
    force, angle = plant.outputs()["flexor_N"], plant.outputs()["angle_deg"]
    assert contracted[0] < contracted[1] < contracted[2] == 20
    assert abs(force[2] - force[1]) < 0.05 * force[2] and angle[2] - angle[1] > 0.5
    assert angle[0] < 2.0 < 15.0 < angle[1]
