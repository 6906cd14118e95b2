"""The joint scenarios on the physics: the cascade turns the link to the reference, never
through the limits, the same way whatever the batch, and the CLI reports degrees."""
import json

import numpy as np
import pytest

from smamuscle import catalog, cli, metrics
from smamuscle.simulate import simulate

pytestmark = pytest.mark.physics
LIMIT_DEG = 25.0                                              # models/scene_joint.xml


LEVEL_STEPS = 50                                              # sma-joint-step: 10 s at 0.2 s


@pytest.fixture(scope="module")
def first_level():
    """The first level of sma-joint-step (rest at 0° to -7.5°), runs 0 and 1."""
    return simulate(catalog.load("sma-joint-step"), seed=0, runs=(0, 1), n_steps=LEVEL_STEPS)


def test_the_cascade_turns_the_link_to_the_reference_and_holds_it(first_level):
    """From rest, -7.5°: the extensor is recruited, the link turns past -6° within 2 s and
    stays within ±2° of the reference over the level's last 4 s (a broken feedback sign, or no
    recruitment, leaves it at 0°)."""
    angle = first_level.y_true
    assert first_level.metadata["output_unit"] == "deg" and np.all(first_level.y_ref == -7.5)
    assert np.all(angle[:10].min(axis=0) < -6.0)
    assert np.all(np.abs(angle[-20:] + 7.5) < 2.0)


def test_the_integral_action_settles_the_set_point_the_proportional_law_stops_short_of(first_level):
    """The first level, -7.5°: with the integral (0.03 per deg and step, the default) both runs
    end within ±0.5° of it; without it run 1 stays more than 0.5° off: the wires' hysteresis
    holds the link short of the set-point."""
    settled = first_level.step_settling_steps()[0]
    assert np.all((settled >= 0) & (settled <= 25)) and np.all(np.abs(first_level.y_true[-1] + 7.5) <= 0.5)
    proportional = simulate(catalog.load("sma-joint-step").with_parameters(angle_integral_gain_per_deg=0.0),
                            seed=0, runs=(0, 1), n_steps=LEVEL_STEPS)
    assert np.abs(proportional.y_true[-1] + 7.5).max() > 0.5
    assert proportional.step_settling_steps()[0, 1] < 0


def test_summing_only_the_errors_near_the_set_point_keeps_the_integral_from_winding_up(first_level):
    """The integral over every error since the step (no band, as it was) sums the move's
    7.5° through the wires' ~1 s heating delay: both runs swing past -12° (4.5° over); summing
    only those within the 3° band (the default) they stay within 2° of -7.5°."""
    assert np.all(first_level.y_true.min(axis=0) > -9.5)
    every_error = simulate(catalog.load("sma-joint-step").with_parameters(angle_integral_band_deg=1e3),
                           seed=0, runs=(0, 1), n_steps=LEVEL_STEPS)
    assert np.all(every_error.y_true.min(axis=0) < -12.0)


def test_the_previewed_step_heats_before_the_reference_steps_and_settles_within_2_s():
    """The 15° step (-7.5° to +7.5° at step 50), runs 0 and 1: previewed the refractory
    model's four heating steps (0.8 s), the link leaves -7.5° ± 0.5° two steps before the
    reference steps and settles within ±0.5° in at most 10 steps (2 s) after it. With the
    old two-step preview it left at the step itself."""
    trace = simulate(catalog.load("sma-joint-step"), seed=0, runs=(0, 1))
    assert np.all(np.abs(trace.y_true[LEVEL_STEPS - 10:LEVEL_STEPS - 5] + 7.5) <= 0.5)    # held at -7.5°
    left = np.argmax(trace.y_true[LEVEL_STEPS - 10:] > -7.5 + 0.5, axis=0) + LEVEL_STEPS - 10
    assert np.all(left <= LEVEL_STEPS - 2)
    settled = trace.step_settling_steps()[1]
    assert np.all((settled >= 0) & (settled <= 10))


def test_the_link_never_reaches_its_limits(first_level):
    assert np.all(np.abs(first_level.y_true) < LIMIT_DEG - 2.0)


def test_a_run_is_the_same_alone_and_in_a_batch(first_level):
    alone = simulate(catalog.load("sma-joint-step"), seed=0, runs=(1,), n_steps=LEVEL_STEPS)
    np.testing.assert_array_equal(alone.y_true[:, 0], first_level.y_true[:, 1])
    np.testing.assert_array_equal(alone.broadcast[:, 0], first_level.broadcast[:, 1])


def test_the_run_json_reports_the_angle_and_each_step_settling(tmp_path, capsys):
    out = tmp_path / "run.json"
    assert cli.main(["run", "sma-joint-step", "--steps", "6", "--set", "level_steps=2", "--json", str(out)]) == 0
    run = json.loads(out.read_text())
    assert run["output_unit"] == "deg" and run["reference"] == "tracking"
    assert len(run["step_settling_s"]) == 2 and run["peak_stress_MPa"] > 0 and run["joule_energy_J"] > 0
    assert "deg" in capsys.readouterr().out


def test_the_monte_carlo_reports_how_many_levels_settle_as_the_traces_do(first_level, tmp_path, capsys):
    """The first level (50 steps) and the second's first 5, runs 0 and 1: the Monte Carlo's
    per-level settling is the traces' (the first level settles in both runs)."""
    out = tmp_path / "mc.json"
    steps = LEVEL_STEPS + 5
    assert cli.main(["montecarlo", "sma-joint-step", "--runs", "2", "--steps", str(steps), "--json", str(out)]) == 0
    run = json.loads(out.read_text())
    trace = simulate(catalog.load("sma-joint-step"), seed=0, runs=(0, 1), n_steps=steps)
    assert run["level_settling_steps"] == trace.step_settling_steps().T.tolist()
    levels = run["level_settling_step"]
    assert levels["levels"] == 2 and levels["steps"] == 4 and levels["settled"] >= 2
    assert f"each level settles: {levels['settled']} of 4" in capsys.readouterr().out


@pytest.mark.parametrize("setting, problem", [("co_contraction=2", "co_contraction"),
                                              ("amplitude_deg=30", "amplitude_deg"),
                                              ("frequency_Hz=5", "Nyquist")])
def test_bad_joint_settings_are_refused_with_exit_code_2(setting, problem, capsys):
    assert cli.main(["run", "sma-joint-sine", "--steps", "2", "--set", setting]) == 2
    assert problem in capsys.readouterr().err


def test_the_two_link_arm_of_the_users_own_tracks_its_elbow_angle():
    """scenarios/two_link_arm.py: bundles attached to a model written in the script, the elbow's
    jointpos sensor as the output, the wires cut to their 0.1 m paths."""
    from pathlib import Path

    from smamuscle.physics.bundle import UserScene

    scenario = catalog.load(str(Path(__file__).parents[2] / "scenarios" / "two_link_arm.py"))
    setup = scenario.setup()
    rig = setup.plant.rig
    assert isinstance(rig.scene, UserScene) and rig.scene.name == "two-link arm" and rig.output == "angle"
    assert rig.wire.length_m == 0.1 and rig.wire.pre_strain == 0.02
    trace = simulate(scenario, seed=0, runs=(0,), n_steps=6, setup=setup)
    assert trace.metadata["output_unit"] == "deg" and trace.counts.shape[-1] == 2 * len(trace.metadata["plant_states"])
    assert 2.0 < trace.y_true[-1, 0] < 12.0                  # the sine's rise, 6 steps in (7.1° at 2.4 s)


def test_a_model_of_the_users_has_no_built_in_spring(capsys):
    from pathlib import Path

    arm = str(Path(__file__).parents[2] / "scenarios" / "two_link_arm.py")
    assert "joint_spring_N_m_per_rad" not in catalog.load(arm).parameters.as_dict()
    assert cli.main(["run", arm, "--steps", "1", "--set", "joint_spring_N_m_per_rad=1"]) == 2
    assert "unknown parameter 'joint_spring_N_m_per_rad'" in capsys.readouterr().err


def _script(name: str):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[2] / "scenarios" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


def test_the_sine_error_script_splits_the_runs_mean_squared_error():
    """scenarios/joint_sine_error.py on one cycle (50 steps), runs 0-2: shared² + spread² is
    the runs' mean squared error (their RMS errors, squared and averaged); the runs differ
    (their own recruitment draws); and the mean error's first harmonic is the mean response's
    miss of the reference phasor, |R − 1| · 10°, with R from metrics.sine_response."""
    scenario = catalog.load("sma-joint-sine").with_parameters(sine_cycles=1)
    trace = simulate(scenario, seed=0, runs=range(3))
    result = _script("joint_sine_error").split(trace, 0.1)
    rms = np.array(result["rms_error_deg"])
    assert result["shared_deg"] ** 2 + result["spread_deg"] ** 2 == pytest.approx(np.mean(rms ** 2), rel=1e-12)
    assert result["spread_deg"] > 0.1 and result["harmonic_orders"] == [1, 2, 3, 4, 5]
    gain, phase = metrics.sine_response(trace.true_output.mean(axis=1), trace.y_ref, 50.0)
    miss = abs(gain[0] * np.exp(1j * np.radians(phase[0])) - 1.0) * 10.0
    assert result["mean_error_harmonics_rms_deg"][0] * np.sqrt(2) == pytest.approx(miss, rel=1e-9)


#: one co-contracted wire, elastic when heated, in place of a cold one: r² (E_A − E_M) A / L
ELASTIC_WIRE_N_M_PER_RAD = 0.005 ** 2 * (75e9 - 28e9) * np.pi * 50e-6 ** 2 / 0.1


def test_the_relaxed_joint_is_as_stiff_as_its_cold_wires_and_its_spring_by_hand():
    """scenarios/joint_stiffness.py at co_contraction 0: a 50 g mass on the link (Δτ = Δm g r_c)
    deflects it by Δτ / K one period later, before the controller answers, with K = the cold
    wires' elasticity on both sides of the pulley, r² · 100 wires · E_M A / L = 0.005² · 100 ·
    28 GPa · π (50 µm)² / 0.1 m = 5.50 N m/rad, plus the sine's 1.5 N m/rad return spring."""
    row = _script("joint_stiffness").stiffness(0.0, 2.0, 0.05, at=15, runs=1, seed=0, settings=[])
    spring = catalog.load("sma-joint-sine").parameters.joint_spring_N_m_per_rad
    by_hand = 0.005 ** 2 * 100 * 28e9 * np.pi * 50e-6 ** 2 / 0.1 + spring
    assert spring == 1.5
    assert row["torque_N_m"] == pytest.approx(0.05 * 9.81 * 0.05, rel=1e-3)
    assert row["stiffness_N_m_per_rad"] == pytest.approx(by_hand, rel=0.05)


def test_co_contraction_stiffens_the_joint_only_where_its_heated_wires_are_elastic():
    """Co-contraction c heats 2 c N = 30 wires at c = 0.3. Installed at 2 %, a heated wire held
    stretched by its antagonist stays part-transformed (martensite fraction > 0.4): a force that
    hardly depends on its length, so the joint is no stiffer than at c = 0 (it softens a little,
    a cold elastic wire traded for a plateau). Installed at 0.5 % it recovers (fraction < 0.2)
    and is elastic: the joint stiffens by more than 0.8 N m/rad, and by less than the bound of
    30 fully elastic wires in place of cold ones, 30 r² (E_A − E_M) A / L = 2.77 N m/rad (the
    remaining few percent of martensite soften it)."""
    script = _script("joint_stiffness")
    rise = {}
    for pre in (2.0, 0.5):
        relaxed, co_contracted = (script.stiffness(c, pre, 0.05, at=15, runs=1, seed=0, settings=[])
                                  for c in (0.0, 0.3))
        rise[pre] = co_contracted["stiffness_N_m_per_rad"] - relaxed["stiffness_N_m_per_rad"]
    assert rise[2.0] < 0.25
    assert 0.8 < rise[0.5] < 30 * ELASTIC_WIRE_N_M_PER_RAD
    fractions = {}
    for pre in (2.0, 0.5):
        sc = catalog.load("sma-joint-sine").with_parameters(angle_integral_gain_per_deg=0.0, control_period_s=0.4,
                                                            amplitude_deg=0.0, co_contraction=0.3,
                                                            joint_pre_strain_percent=pre)

        def heated(step, pre=pre):
            if step.t == 15:
                xi = step.plant.unit_signals()["martensite_fraction"][0]
                fractions[pre] = xi[xi < 0.9]
        simulate(sc, seed=0, runs=(0,), observers=[heated], n_steps=16)
    assert len(fractions[2.0]) >= 25 and fractions[2.0].min() > 0.4
    assert len(fractions[0.5]) >= 25 and fractions[0.5].max() < 0.2


def test_the_pre_strain_is_the_built_in_joints_and_scales_its_reach(capsys):
    """joint_pre_strain_percent reaches the wires, not their calibration (the isometric bench's,
    the same F_c at 0.5 % as at 2 %); the plant's settings name it only off its default; at 0.5 %
    the reach is a quarter of 20°, and a sine beyond it is refused with exit code 2."""
    low = catalog.load("sma-joint-sine").with_parameters(joint_pre_strain_percent=0.5, amplitude_deg=4.0).setup()
    default = catalog.load("sma-joint-sine").setup()
    assert low.plant.rig.joint_pre_strain == 0.005 and low.plant.bundle.wire.pre_strain == 0.005
    assert default.plant.bundle.wire.pre_strain == 0.02
    assert low.policy.unit_force_N == default.policy.unit_force_N
    assert low.plant.rig.as_dict()["joint_pre_strain"] == 0.005
    assert "joint_pre_strain" not in default.plant.rig.as_dict()
    assert cli.main(["run", "sma-joint-sine", "--steps", "1", "--set", "joint_pre_strain_percent=0.5"]) == 2
    assert "at most ±5° at joint_pre_strain_percent=0.5" in capsys.readouterr().err
    from pathlib import Path

    arm = str(Path(__file__).parents[2] / "scenarios" / "two_link_arm.py")
    assert cli.main(["run", arm, "--steps", "1", "--set", "joint_pre_strain_percent=1"]) == 2
    assert "unknown parameter 'joint_pre_strain_percent'" in capsys.readouterr().err
    assert cli.main(["run", arm, "--steps", "1", "--set", "amplitude_deg=21"]) == 2     # the unscaled reach
    err = capsys.readouterr().err
    assert "at most ±20° (its limits" in err and "joint_pre_strain_percent" not in err


def test_the_readmes_ten_lines_are_the_two_link_arm_script():
    from pathlib import Path

    root = Path(__file__).parents[2]
    readme, script = (root / "README.md").read_text(), (root / "scenarios" / "two_link_arm.py").read_text()
    block = readme.split("This is its heart:\n\n```python\n", 1)[1].split("```", 1)[0]
    lines = block.strip().splitlines()
    assert len(lines) <= 10 and all(line in script.splitlines() for line in lines)


def test_the_scenarios_parameters_reach_the_joint_controller():
    setup = catalog.load("sma-joint-sine").with_parameters(co_contraction=0.2, angle_gain_per_deg=0.07).setup()
    policy = setup.policy
    assert (policy.co_contraction, policy.angle_gain_per_deg, policy.preview_steps) == (0.2, 0.07, 2)
    assert policy.limb.spring_N_m_per_rad == 1.5 and setup.plant.rig.control_period_s == 0.2
    step = catalog.load("sma-joint-step").setup()
    assert step.policy.limb.spring_N_m_per_rad == 1.5 and step.plant.rig.control_period_s == 0.2
    assert (step.policy.angle_gain_per_deg, step.policy.angle_integral_band_deg) == (0.02, 3.0)
    assert policy.limb.moment_arm_m == 0.005
    assert policy.limb.level_gravity_torque_N_m == pytest.approx(0.02 * 9.81 * 0.05)         # m g r_c
    assert policy.n_units == 50 and catalog.load("sma-joint-step").parameters.preview_steps == 4
