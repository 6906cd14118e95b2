"""A Gymnasium interface for learned broadcast policies (the ``gym`` extra).

``import smamuscle.gym`` registers ``smamuscle/Recruitment-v0``::

    env = gymnasium.make("smamuscle/Recruitment-v0", scenario="sma-kalman", n_units=50)
    obs, info = env.reset(seed=0, options={"run_index": 3})   # run 3 of seed 0, as the CLI's

The environment is the scenario's closed loop with the policy taken out: its plant and
its estimator. Each step broadcasts the action to every unit, runs one control period
and measures.

- **Observation** (``Box``, float64): the measured output y(t) and y_ref(t); with
  ``observe="estimate"`` also the estimator's N̂(t|t) (m values) and the diagonal of its
  covariance P (m values; zeros for an estimator without one). A dropped sample is NaN.
- **Action**: the broadcast probabilities, ``Box(0, 1, (n_params,))`` (float64).
- **Reward**: −|y_true(t) − y_ref(t)| / |y_ref(t)|, from the plant's true output, as the
  metrics use it (the observation is the measurement).
- **Episode end**: terminated when the run has settled (three consecutive true outputs
  in the 2 % band; ``info["settling_step"]`` is then the paper's settling step);
  truncated at the scenario's Monte Carlo horizon (``max_steps`` to change it). A step
  after the end, or before the first reset, raises ``gymnasium.error.ResetNeeded``:
  call ``reset()``.
- **Seeds**: ``reset(seed=S, options={"run_index": k})`` is run k of seed S, the same run
  as ``smamuscle run SCENARIO --seed S --run-index k``. Without a seed, a fresh episode:
  its seed is drawn from the environment's ``np_random`` (Gymnasium's contract), so
  ``reset(seed=S)`` followed by seedless resets replays the same sequence of episodes.

``gymnasium.make_vec("smamuscle/Recruitment-v0", num_envs=n,
vectorization_mode="vector_entry_point", ...)`` gives :class:`RecruitmentVectorEnv`: one
batched plant running runs k .. k+n−1. Its episodes run together: it does not
autoreset (``autoreset_mode`` DISABLED), it steps on until every run has ended, and
``reset`` restarts every sub-environment.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from . import catalog, metrics
from .plant import run_seeds
from .simulate import Sample, Stepper

ENV_ID = "smamuscle/Recruitment-v0"
OBSERVATIONS = ("output", "estimate")


def episode_seed(np_random: np.random.Generator, seed: int | None) -> int:
    """The campaign seed of an episode: ``seed`` itself, or, without one, drawn from the
    environment's generator (seeded by the last ``reset(seed=...)``, else by the OS)."""
    return int(seed) if seed is not None else int(np_random.integers(0, 2**63 - 1))


class _Loop:
    """The closed loop of ``n`` runs without its policy: the scenario's plant and estimator on
    :class:`~smamuscle.simulate.Stepper`, the agent's action as the broadcast."""

    def __init__(self, scenario: str, observe: str, max_steps: int | None, parameters: dict, observers=()):
        if observe not in OBSERVATIONS:
            raise ValueError(f"observe must be one of {OBSERVATIONS}, got {observe!r}")
        self.scenario = catalog.load(scenario).with_parameters(**parameters)
        setup = self.scenario.setup()
        self.plant, self.estimator, self.observe = setup.plant, setup.estimator, observe
        self.horizon = setup.horizon if max_steps is None else int(max_steps)
        if self.horizon < 2:
            raise ValueError(f"max_steps must be >= 2 (the first step is the reset), got {max_steps!r}")
        self.stepper = Stepper(self.plant, self.estimator, setup.reference_values(self.horizon), observers)
        self._sample: Sample | None = None                # None until the first reset
        self._ended = True
        self.n_params = len(self.plant.agent_model.parameter_names)
        self.m = self.estimator.model.n_states

    @property
    def observation_size(self) -> int:
        return 2 + (2 * self.m if self.observe == "estimate" else 0)

    @property
    def sample(self) -> Sample:
        if self._sample is None:
            raise gymnasium.error.ResetNeeded("the episode has not begun: call reset() before step()")
        return self._sample

    @property
    def settled(self) -> np.ndarray:
        return self.sample.settled_at

    @property
    def y_true(self) -> np.ndarray:
        return self.sample.y_true

    @property
    def t(self) -> int:
        return self.sample.t

    def start(self, seed: int, first_run: int, n: int) -> np.ndarray:
        self._sample, self._ended = self.stepper.reset(run_seeds(seed, range(first_run, first_run + n))), False
        return self._observation()

    def _observation(self) -> np.ndarray:
        sample = self.sample
        parts = [sample.y[:, None], np.full((len(sample.y), 1), sample.y_ref)]
        if self.observe == "estimate":
            P = sample.estimate.covariance
            counts = sample.estimate.counts
            variance = np.zeros_like(counts) if P is None else np.diagonal(P, axis1=-2, axis2=-1)
            parts += [counts, variance]
        return np.concatenate(parts, axis=1).astype(np.float64)

    def advance(self, action: np.ndarray):
        if self._ended:
            raise gymnasium.error.ResetNeeded("the episode has ended (terminated or truncated) or not begun: "
                                              "call reset() before step()")
        action = np.clip(np.asarray(action, dtype=float).reshape(-1, self.n_params), 0.0, 1.0)
        sample = self.stepper.step(action)
        assert sample is not None, "the horizon ends the episode before the stepper's last sample"
        self._sample = sample
        observation = self._observation()
        reference = sample.y_ref
        reward = -np.abs(sample.y_true - reference) / (abs(reference) if reference else 1.0)
        terminated = sample.settled_at != metrics.UNSETTLED
        truncated = np.full(len(reward), sample.t >= self.horizon - 1) & ~terminated
        self._ended = bool(np.all(terminated | truncated))
        return observation, reward, terminated, truncated

    def spaces(self):
        observation = spaces.Box(-np.inf, np.inf, (self.observation_size,), dtype=np.float64)
        action = spaces.Box(0.0, 1.0, (self.n_params,), dtype=np.float64)
        return observation, action


class RecruitmentEnv(gymnasium.Env):
    """One run of a scenario's closed loop, the policy left to the agent; see the module."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "paper-kalman", observe: str = "output", max_steps: int | None = None,
                 observers=(), **parameters):
        self.loop = _Loop(scenario, observe, max_steps, parameters, observers)
        self.observation_space, self.action_space = self.loop.spaces()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        run_index = int((options or {}).get("run_index", 0))
        observation = self.loop.start(episode_seed(self.np_random, seed), run_index, 1)
        return observation[0], self._info(0)

    def step(self, action):
        observation, reward, terminated, truncated = self.loop.advance(action)
        return observation[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info(0)

    def _info(self, i: int) -> dict:
        loop = self.loop
        info = {"t": loop.t, "y_true": float(loop.y_true[i])}
        if loop.settled[i] != metrics.UNSETTLED:
            info["settling_step"] = int(loop.settled[i])
        return info


class RecruitmentVectorEnv(VectorEnv):
    """``num_envs`` runs on one batched plant (runs k .. k+n−1 of the seed); no autoreset."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, num_envs: int = 1, scenario: str = "paper-kalman", observe: str = "output",
                 max_steps: int | None = None, observers=(), **parameters):
        self.num_envs = int(num_envs)
        self.loop = _Loop(scenario, observe, max_steps, parameters, observers)
        self.single_observation_space, self.single_action_space = self.loop.spaces()
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = options or {}
        mask = options.get("reset_mask")
        if mask is not None and not np.all(mask):
            raise ValueError("RecruitmentVectorEnv resets every sub-environment together (its runs share one "
                             "batched plant); call reset() without a partial reset_mask")
        super().reset(seed=seed)
        observation = self.loop.start(episode_seed(self.np_random, seed), int(options.get("run_index", 0)),
                                      self.num_envs)
        return observation, {}

    def step(self, actions):
        observation, reward, terminated, truncated = self.loop.advance(actions)
        settled = self.loop.settled
        return observation, reward, terminated, truncated, {"settling_step": settled.copy()}


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point=RecruitmentEnv, vector_entry_point=RecruitmentVectorEnv,
                       disable_env_checker=True)
