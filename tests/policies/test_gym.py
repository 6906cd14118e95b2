"""The Gymnasium interface (the gym extra): check_env, seeds, the CLI's run reproduced."""
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import smamuscle.gym  # noqa: E402,F401  (registers smamuscle/Recruitment-v0)
from smamuscle import catalog, control  # noqa: E402
from smamuscle.simulate import simulate  # noqa: E402


def test_the_environment_passes_check_env():
    from gymnasium.utils.env_checker import check_env
    env = gymnasium.make("smamuscle/Recruitment-v0", scenario="paper-kalman", observe="estimate")
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("scenario, seed, run", [("paper-kalman", 3, 2),
                                                 pytest.param("sma-kalman", 0, 1, marks=pytest.mark.physics)])
def test_the_k_step_policy_acting_on_the_observed_estimate_reproduces_smamuscle_run(scenario, seed, run):
    env = gymnasium.make("smamuscle/Recruitment-v0", scenario=scenario, observe="estimate")
    model = catalog.load(scenario).setup().estimator.model
    policy = control.LookAhead(model, "K-step")
    m = model.n_states
    trace = simulate(catalog.load(scenario), seed=seed, runs=[run], n_steps=30)
    obs, info = env.reset(seed=seed, options={"run_index": run})
    for t in range(29):
        np.testing.assert_array_equal(obs[0], trace.y[t, 0])
        np.testing.assert_array_equal(obs[2:2 + m], trace.estimates[t, 0])
        action = policy.choose(obs[None, 2:2 + m], np.array([obs[1]]))[0]
        np.testing.assert_array_equal(action, trace.broadcast[t, 0])
        obs, reward, terminated, truncated, info = env.step(action)
        assert reward == pytest.approx(-abs(trace.y_true[t + 1, 0] - trace.y_ref[t + 1]) / trace.y_ref[t + 1])
        if terminated:
            assert info["settling_step"] == trace.settling_step()[0]
            break
    else:
        pytest.fail("the run did not settle in 30 steps")


def test_the_vector_environment_runs_its_runs_like_single_ones():
    vec = gymnasium.make_vec("smamuscle/Recruitment-v0", num_envs=4, vectorization_mode="vector_entry_point",
                             scenario="paper-kalman")
    single = gymnasium.make("smamuscle/Recruitment-v0", scenario="paper-kalman")
    obs, _ = vec.reset(seed=5, options={"run_index": 10})
    one, _ = single.reset(seed=5, options={"run_index": 12})
    actions = np.tile([0.4, 0.0], (4, 1))
    for _ in range(3):
        np.testing.assert_array_equal(obs[2], one)
        obs, reward, terminated, truncated, _ = vec.step(actions)
        one, *_ = single.step(actions[2])
    assert obs.shape == (4, 2) and reward.shape == (4,)


def _single(**kwargs):
    return gymnasium.make("smamuscle/Recruitment-v0", scenario="paper-kalman", **kwargs)


def _vector(**kwargs):
    return gymnasium.make_vec("smamuscle/Recruitment-v0", num_envs=3, vectorization_mode="vector_entry_point",
                              scenario="paper-kalman", **kwargs)


@pytest.mark.hostile("Gymnasium misuse")
def test_a_step_after_truncation_asks_for_reset_and_reset_starts_again():
    env = _single(max_steps=4)                          # broadcasting nothing never settles
    for _ in range(2):
        env.reset(seed=0)
        ends = [env.step(np.zeros(2))[2:4] for _ in range(3)]
        assert ends == [(False, False), (False, False), (False, True)]
        with pytest.raises(gymnasium.error.ResetNeeded, match=r"call reset\(\)"):   # was an IndexError
            env.step(np.zeros(2))


@pytest.mark.hostile("Gymnasium misuse")
def test_a_step_after_termination_asks_for_reset():
    env = _single(observe="estimate")
    policy = control.LookAhead(catalog.load("paper-kalman").setup().estimator.model, "K-step")
    obs, _ = env.reset(seed=3, options={"run_index": 2})
    terminated = False
    while not terminated:
        obs, _, terminated, truncated, info = env.step(policy.choose(obs[None, 2:8], obs[None, 1])[0])
        assert not truncated
    with pytest.raises(gymnasium.error.ResetNeeded, match=r"call reset\(\)"):
        env.step(np.zeros(2))


@pytest.mark.hostile("Gymnasium misuse")
def test_the_vector_environment_asks_for_reset_once_every_run_has_ended():
    vec = _vector(max_steps=4)
    vec.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, _ = vec.step(np.zeros((3, 2)))
    assert truncated.all() and not terminated.any()
    with pytest.raises(gymnasium.error.ResetNeeded, match=r"sub-environments \[0, 1, 2\] have ended"):
        vec.step(np.zeros((3, 2)))
    vec.reset(seed=0)
    assert vec.step(np.zeros((3, 2)))[1].shape == (3,)


@pytest.mark.hostile("Gymnasium misuse")
def test_stepping_before_the_first_reset_or_with_no_step_to_take_is_refused():
    from smamuscle.gym import RecruitmentEnv
    with pytest.raises(gymnasium.error.ResetNeeded, match=r"call reset\(\)"):
        RecruitmentEnv("paper-kalman").step(np.zeros(2))
    with pytest.raises(ValueError, match="max_steps must be >= 2"):  # a one-sample horizon has no step
        RecruitmentEnv("paper-kalman", max_steps=1)


def _first_outputs(env, n_steps=8, **reset):
    obs, _ = env.reset(**reset)
    outputs = [obs[0]]
    for _ in range(n_steps):
        obs, *_ = env.step(np.full(env.action_space.shape, 0.3))
        outputs.append(obs[0])
    return outputs


def test_reset_without_a_seed_draws_a_fresh_episode_and_a_seed_replays_the_sequence():
    """Gymnasium's contract: seedless resets continue the environment's generator."""
    env = gymnasium.make("smamuscle/Recruitment-v0", scenario="paper-kalman", sensor_noise_sd=0.5)
    first = _first_outputs(env, seed=7)
    fresh = [_first_outputs(env) for _ in range(3)]
    assert all(f != first for f in fresh) and fresh[0] != fresh[1] != fresh[2]
    assert _first_outputs(env, seed=7) == first
    assert [_first_outputs(env) for _ in range(3)] == fresh


def test_a_gymnasium_episode_is_observed_and_recorded_like_a_run(tmp_path):
    """The environment drives the loop's own Stepper, so observers and recordings work for it."""
    from smamuscle.viz import recorder as record
    from smamuscle.viz import streams
    from tests.rrd import read, scalars
    stream = streams.Stream("gym", path=tmp_path / "episode.rrd")
    recorder = record.Recorder(stream.rec, catalog.load("paper-kalman"), 3)
    env = gymnasium.make("smamuscle/Recruitment-v0", scenario="paper-kalman", observers=(recorder,))
    obs, _ = env.reset(seed=3)
    measured, actions = [obs[0]], np.random.default_rng(0).uniform(0.0, 0.6, (12, 2))
    for action in actions:
        obs, *_ = env.step(action)
        measured.append(obs[0])
    recorder.finish()
    stream.close()
    found = read(tmp_path / "episode.rrd")
    np.testing.assert_array_equal(scalars(found, "/force/measured")[:, 0], measured[:-1])  # each broadcast step
    assert len(scalars(found, "/force/reference")) == len(actions)


def _steps(vec, n):
    return [vec.step(np.full((vec.num_envs, 2), 0.2)) for _ in range(n)]


def test_next_step_autoreset_restarts_an_ended_episode_on_the_following_step():
    from gymnasium.vector import AutoresetMode
    vec = _vector(max_steps=4, autoreset_mode=AutoresetMode.NEXT_STEP)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    first, _ = vec.reset(seed=2)
    (*_, (_, _, _, truncated, info), (obs, reward, terminated, truncated_after, info_after)) = _steps(vec, 4)
    assert truncated.all() and list(info["t"]) == [3, 3, 3]
    assert not (terminated | truncated_after).any() and (reward == 0).all() and list(info_after["t"]) == [0, 0, 0]
    np.testing.assert_array_equal(obs[:, 1], first[:, 1])             # a new episode starts at y_ref(0)
    assert _steps(vec, 1)[0][4]["t"].tolist() == [1, 1, 1]               # and runs on, with no reset() called


def test_same_step_autoreset_reports_the_final_observation_and_restarts_at_once():
    from gymnasium.vector import AutoresetMode
    vec = _vector(max_steps=4, autoreset_mode="SameStep")
    vec.reset(seed=2)
    *_, (obs, _, _, truncated, info) = _steps(vec, 3)
    assert truncated.all() and list(info["t"]) == [0, 0, 0] and info["_final_obs"].all()
    assert all(f is not None and f.shape == obs[0].shape for f in info["final_obs"])
    assert list(info["final_info"]["t"]) == [3, 3, 3]
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP


def test_a_partial_reset_restarts_only_the_masked_sub_environments():
    vec = _vector(max_steps=10)
    vec.reset(seed=4)
    _steps(vec, 3)
    obs, info = vec.reset(options={"reset_mask": np.array([True, False, True])})
    assert list(info["_t"]) == [True, False, True] and list(info["t"][[0, 2]]) == [0, 0]
    assert list(_steps(vec, 1)[0][4]["t"]) == [1, 4, 1]
    for bad in ([True, False], [False, False, False]):
        with pytest.raises(ValueError, match="one bool per sub-environment"):
            vec.reset(options={"reset_mask": np.array(bad)})
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        _vector(autoreset_mode="sometimes")


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_the_vector_environment_autoresets_as_gymnasiums_sync_vector_env(mode):
    """The oracle: SyncVectorEnv over single environments, same mode. With no broadcast every unit
    stays relaxed, so every run gives the same output and only the autoreset logic differs."""
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    from smamuscle.gym import RecruitmentEnv
    ours = _vector(max_steps=4, autoreset_mode=mode)
    sync = SyncVectorEnv([lambda: RecruitmentEnv("paper-kalman", max_steps=4)] * 3,
                         autoreset_mode=AutoresetMode(mode))
    def idle(vec):
        return [vec.step(np.zeros((3, 2))) for _ in range(9)]
    for result, expected in zip((ours.reset(seed=1), *idle(ours)), (sync.reset(seed=1), *idle(sync))):
        for got, want in zip(result[:-1], expected[:-1]):
            np.testing.assert_array_equal(got, want)
        got_info, want_info = result[-1], expected[-1]
        assert sorted(got_info) == sorted(want_info)
        for key in ("t", "_t", "y_true"):
            np.testing.assert_array_equal(got_info[key], want_info[key])


@pytest.mark.physics
def test_an_agent_drives_both_bundles_of_a_joint():
    """The joint's action is both bundles' broadcasts side by side, its estimate both bundles'
    counts: the joint controller acting through the environment reproduces the scenario's run."""
    env = gymnasium.make("smamuscle/Recruitment-v0", scenario="sma-joint-step", observe="estimate")
    setup = catalog.load("sma-joint-step").setup()
    m = setup.policy.model.n_states                     # the bundle's calibrated states (10 at 0.2 s)
    assert m == 10 and env.action_space.shape == (4,) and env.observation_space.shape == (2 + 2 * 2 * m,)
    trace = simulate(catalog.load("sma-joint-step"), seed=0, runs=[0], n_steps=4)
    env.reset(seed=0, options={"run_index": 0})
    for t in range(3):
        obs, *_ = env.step(trace.broadcast[t, 0])
        np.testing.assert_array_equal(obs[0], trace.y[t + 1, 0])
        np.testing.assert_array_equal(obs[2:2 + 2 * m], trace.estimates[t + 1, 0])
    assert setup.plant.n_units == 50
