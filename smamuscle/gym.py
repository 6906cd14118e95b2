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
  A joint's two bundles each have their own: the action and the estimate are both
  bundles' side by side (2 n_params and 2 m values).
- **Reward**: −|y_true(t) − y_ref(t)| / |y_ref(t)| (/ 1 where y_ref is 0), from the plant's
  true output, as the metrics use it (the observation is the measurement).
- **Episode end**: terminated when the run has settled (three consecutive true outputs
  in the output's band, 2 % or ±0.5° for an angle; ``info["settling_step"]`` is then the
  paper's settling step);
  truncated at the scenario's Monte Carlo horizon (``max_steps`` to change it). A step
  after the end, or before the first reset, raises ``gymnasium.error.ResetNeeded``:
  call ``reset()``.
- **Seeds**: ``reset(seed=S, options={"run_index": k})`` is run k of seed S, the same run
  as ``smamuscle run SCENARIO --seed S --run-index k``. Without a seed, a fresh episode:
  its seed is drawn from the environment's ``np_random`` (Gymnasium's contract), so
  ``reset(seed=S)`` followed by seedless resets replays the same sequence of episodes.

``observers`` (e.g. a :class:`~smamuscle.viz.recorder.Recorder`) see every broadcast step of
an episode, as they see a run's: the environment drives the loop's own
:class:`~smamuscle.simulate.Stepper`.

``gymnasium.make_vec("smamuscle/Recruitment-v0", num_envs=n,
vectorization_mode="vector_entry_point", autoreset_mode=..., ...)`` gives
:class:`RecruitmentVectorEnv`: n sub-environments, sub-environment i run k + i of the seed
(``options={"run_index": k}``). ``autoreset_mode`` (``metadata["autoreset_mode"]``):

- ``AutoresetMode.DISABLED`` (the default): nothing restarts by itself;
  ``reset(options={"reset_mask": mask})`` restarts the masked sub-environments, and a step
  while any has ended raises ``ResetNeeded`` naming them;
- ``AutoresetMode.NEXT_STEP``: the step after a sub-environment's episode ends restarts it
  (its action is ignored; reward 0, not terminated or truncated);
- ``AutoresetMode.SAME_STEP``: the step that ends an episode restarts it and returns the new
  first observation, the final one in ``info["final_obs"]`` (and ``info["final_info"]``).

The infos are Gymnasium's vector layout (``VectorEnv._add_info``: an array per key with a
``_key`` mask), the single environment's ``t``, ``y_true`` and ``settling_step``, the same
as ``SyncVectorEnv`` over :class:`RecruitmentEnv` gives.

A restarted sub-environment without a seed draws a fresh episode from ``np_random``.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from . import catalog, metrics
from .plant import SensedPlant, run_seeds
from .simulate import Sample, Stepper

ENV_ID = "smamuscle/Recruitment-v0"
OBSERVATIONS = ("output", "estimate")


def episode_seed(np_random: np.random.Generator, seed: int | None) -> int:
    """The campaign seed of an episode: ``seed`` itself, or, without one, drawn from the
    environment's generator (seeded by the last ``reset(seed=...)``, else by the OS)."""
    return int(seed) if seed is not None else int(np_random.integers(0, 2**63 - 1))


class _Loop:
    """One run of the closed loop without its policy: the scenario's plant and estimator on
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
        bundles = len(self.plant.bundle_names) if isinstance(self.plant, SensedPlant) else 1   # a joint has two
        self.n_params = len(self.plant.agent_model.parameter_names) * bundles
        self.m = self.estimator.model.n_states * bundles

    @property
    def sample(self) -> Sample:
        if self._sample is None:
            raise gymnasium.error.ResetNeeded("the episode has not begun: call reset() before step()")
        return self._sample

    @property
    def observation_size(self) -> int:
        return 2 + (2 * self.m if self.observe == "estimate" else 0)

    @property
    def terminated(self) -> bool:
        """The run has settled."""
        return self._sample is not None and bool(self._sample.settled_at[0] != metrics.UNSETTLED)

    @property
    def truncated(self) -> bool:
        """The run is at its horizon, unsettled."""
        return self._sample is not None and self._sample.t >= self.horizon - 1 and not self.terminated

    @property
    def at_horizon(self) -> bool:
        return self._sample is None or self._sample.t >= self.horizon - 1

    def start(self, seed: int, run_index: int) -> np.ndarray:
        self._sample = self.stepper.reset(run_seeds(seed, [run_index]))
        return self.observation()

    def observation(self) -> np.ndarray:
        sample = self.sample
        parts: list[np.ndarray] = [sample.y, np.array([sample.y_ref])]
        if self.observe == "estimate":
            P, counts = sample.estimate.covariance, sample.estimate.counts[0]
            parts += [counts, np.zeros_like(counts) if P is None else np.diagonal(P[0])]
        return np.concatenate(parts).astype(np.float64)

    def advance(self, action) -> tuple[np.ndarray, float]:
        """Broadcast ``action`` for one control period: the next observation and reward."""
        if self.at_horizon:
            raise gymnasium.error.ResetNeeded("the episode has ended (terminated or truncated) or not begun: "
                                              "call reset() before step()")
        action = np.clip(np.asarray(action, dtype=float).reshape(1, self.n_params), 0.0, 1.0)
        sample = self.stepper.step(action)
        assert sample is not None, "the horizon ends the episode before the stepper's last sample"
        self._sample = sample
        reference = sample.y_ref
        return self.observation(), float(-abs(sample.y_true[0] - reference) / (abs(reference) if reference else 1.0))

    def info(self) -> dict:
        sample = self.sample
        info = {"t": sample.t, "y_true": float(sample.y_true[0])}
        if self.terminated:
            info["settling_step"] = int(sample.settled_at[0])
        return info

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
        observation = self.loop.start(episode_seed(self.np_random, seed), int((options or {}).get("run_index", 0)))
        return observation, self.loop.info()

    def step(self, action):
        loop = self.loop
        if loop.terminated:
            raise gymnasium.error.ResetNeeded("the episode has ended (terminated): call reset() before step()")
        observation, reward = loop.advance(action)
        return observation, reward, loop.terminated, loop.truncated, loop.info()


AUTORESET_MODES = (AutoresetMode.DISABLED, AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


class RecruitmentVectorEnv(VectorEnv):
    """``num_envs`` runs of a scenario's closed loop (runs k .. k+n−1 of the seed), each on its
    own plant, with Gymnasium's autoreset modes and partial resets; see the module."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, num_envs: int = 1, scenario: str = "paper-kalman", observe: str = "output",
                 max_steps: int | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.DISABLED,
                 **parameters):
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {', '.join(m.value for m in AUTORESET_MODES)} "
                             f"(gymnasium.vector.AutoresetMode), got {autoreset_mode!r}") from None
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.num_envs = int(num_envs)
        self.loops = [_Loop(scenario, observe, max_steps, parameters) for _ in range(self.num_envs)]
        self.single_observation_space, self.single_action_space = self.loops[0].spaces()
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._first_run, self._restart = 0, np.zeros(self.num_envs, dtype=bool)

    @property
    def _mode(self) -> AutoresetMode:
        return self.metadata["autoreset_mode"]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Every sub-environment, or those of ``options["reset_mask"]``; sub-environment i is run
        ``run_index`` + i of ``seed`` (each a fresh episode without a seed)."""
        options = options or {}
        super().reset(seed=seed)
        mask = options.get("reset_mask")
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_envs,) or not mask.any():
            raise ValueError(f"reset_mask needs one bool per sub-environment ({self.num_envs}), at least one "
                             f"true; got {mask.tolist()}")
        if not mask.all() and any(loop._sample is None for loop in self.loops):
            raise gymnasium.error.ResetNeeded("reset every sub-environment once (reset() without a reset_mask) "
                                              "before a partial reset")
        self._first_run = int(options.get("run_index", self._first_run))
        infos: dict = {}
        for i in map(int, np.flatnonzero(mask)):
            self.loops[i].start(episode_seed(self.np_random, seed), self._first_run + i)
            self._restart[i] = False
            infos = self._add_info(infos, self.loops[i].info(), i)
        return self._observations(), infos

    def step(self, actions):
        """One step of every sub-environment, autoreset as Gymnasium's SyncVectorEnv does."""
        actions = np.asarray(actions, dtype=float).reshape(self.num_envs, -1)
        ended = [i for i, loop in enumerate(self.loops) if loop.terminated or loop.truncated]
        if self._mode == AutoresetMode.DISABLED and ended:
            raise gymnasium.error.ResetNeeded(f"sub-environments {ended} have ended (autoreset_mode DISABLED): "
                                              "reset them with reset(options={'reset_mask': mask}) before step()")
        reward = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        infos: dict = {}
        for i, loop in enumerate(self.loops):
            if self._restart[i]:                        # NEXT_STEP: its episode ended at the last step
                loop.start(episode_seed(self.np_random, None), self._first_run + i)
                self._restart[i] = False
            else:
                reward[i] = loop.advance(actions[i])[1]
                terminated[i], truncated[i] = loop.terminated, loop.truncated
                if terminated[i] or truncated[i]:
                    self._restart[i] = self._mode == AutoresetMode.NEXT_STEP
                    if self._mode == AutoresetMode.SAME_STEP:   # restart now, report the final step
                        infos = self._add_info(infos, {"final_obs": loop.observation(), "final_info": loop.info()},
                                               i)
                        loop.start(episode_seed(self.np_random, None), self._first_run + i)
            infos = self._add_info(infos, loop.info(), i)
        return self._observations(), reward, terminated, truncated, infos

    def _observations(self) -> np.ndarray:
        return np.stack([loop.observation() for loop in self.loops])


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point=RecruitmentEnv, vector_entry_point=RecruitmentVectorEnv,
                       disable_env_checker=True)
