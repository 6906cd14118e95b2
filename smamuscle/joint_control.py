"""Control of a joint moved by two antagonistic bundles (docs/design.md, "The joint controller").

A link on a hinge is pulled one way by a flexor and the other by an extensor, each a
bundle of ``n_units`` recruited units. The controller measures the joint angle θ and
broadcasts one transition matrix to each bundle, side by side (the plant's bundle layout,
:class:`~smamuscle.plant.Plant`).

It is a cascade:

- outer, the angle: each period it sets how many units each bundle should have
  recruited, k_flexor = N (c + a⁺), k_extensor = N (c + a⁻), clipped to [0, N], with the
  co-contraction c both bundles hold (which makes the angle follow the counts) and the
  activation a = τ_h(θ_ref) / (r N F_c) + g (θ_ref − θ): the torque that holds the link at
  the reference, τ_h = τ_g + k θ (gravity, and a return spring k on the hinge if it has one),
  over the moment arm r, in units of the bundle's full calibrated pull N F_c (feed-forward),
  plus the angle gain g per degree of error (feedback); a⁺ = max(a, 0), a⁻ = max(−a, 0).
  With ``preview_steps`` L > 0 θ_ref is the reference L steps ahead (a planned trajectory
  known in advance, :class:`~smamuscle.control.StatePolicy`), which makes up for the wires'
  heating delay. While the reference holds a set-point (a value held for at least the
  settling window, from the step where it took it to L steps ahead) a also has
  g_I Σ (θ_ref − θ), the integral of the angle errors measured after that step, clipped
  to ±1: it pushes through the wires' hysteresis, which leaves a proportional law 1-3°
  short of a set-point, and it starts from 0 at every new set-point, so it never winds up
  across a reference that moves. It sums only the errors within ±``angle_integral_band_deg``
  (conditional integration): a larger error is the move itself, the proportional law's to
  close, and summed through the wires' ~1 s heating delay it would wind the integral up
  into an overshoot the cooling wires take seconds to undo;
- inner, per bundle, the paper's recruitment: the K-step look-ahead (eq 26-28) on the
  bundle's calibrated refractory model, in units of one contracted unit, steers the
  predicted count of contracted units to k; the count N̂ is the Kalman filter's (eq 18)
  prediction through the broadcasts, one filter per bundle.

Why the bundles track counts and not their load cells: the link ties the two pulls.
At rest the torque balance fixes F_flexor − F_extensor = τ_h(θ) / r whatever the
controller asks, and the cold antagonist yields on its detwinning plateau at a force
that hardly depends on how many units pull against it. A load cell therefore tells
neither the recruited count nor the angle, and two force references whose difference is
not τ_h / r have no equilibrium (the force loops wind up); what sets the angle is how
many units each side has recruited, which is what this controller commands.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import metrics
from .control import Policy
from .estimate import Estimator, EstimatorState
from .markov import AgentModel


@dataclass(frozen=True)
class Limb:
    """What the controller knows of the limb: the bundles' moment arm r, the gravity
    torque τ_g(θ) = τ_0 cos θ of a link level at θ = 0 (τ_0 = m g r_c) and the stiffness k
    of a return spring on the hinge, relaxed at θ = 0 (0: none)."""

    moment_arm_m: float
    level_gravity_torque_N_m: float
    spring_N_m_per_rad: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.moment_arm_m) and self.moment_arm_m > 0):
            raise ValueError(f"Limb: moment_arm_m must be a finite number > 0, got {self.moment_arm_m!r}")
        if not math.isfinite(self.level_gravity_torque_N_m):
            raise ValueError(f"Limb: level_gravity_torque_N_m must be finite, got {self.level_gravity_torque_N_m!r}")
        if not (math.isfinite(self.spring_N_m_per_rad) and self.spring_N_m_per_rad >= 0):
            raise ValueError(f"Limb: spring_N_m_per_rad must be a finite number >= 0, got {self.spring_N_m_per_rad!r}")

    def gravity_torque_N_m(self, angle_deg) -> np.ndarray:
        """τ_0 cos θ: gravity's torque on the link at ``angle_deg`` (+ = flexion)."""
        return self.level_gravity_torque_N_m * np.cos(np.radians(angle_deg))

    def holding_torque_N_m(self, angle_deg) -> np.ndarray:
        """τ_0 cos θ + k θ: the net torque the bundles must supply to hold the link still at
        ``angle_deg``, against gravity and the spring."""
        return self.gravity_torque_N_m(angle_deg) + self.spring_N_m_per_rad * np.radians(angle_deg)


@dataclass(frozen=True)
class JointState(EstimatorState):
    """The estimate of both bundles and the last measured angle.

    ``counts`` ``(n_runs, bundles · m)`` and ``covariance`` (block diagonal) lay the
    bundles side by side; ``bundles`` holds each bundle's own estimator state;
    ``angle_deg`` ``(n_runs,)`` is the last angle measured (kept through a dropped sample)
    and ``angles_deg`` ``(n_runs, samples)`` every one so far, the last last.
    """

    bundles: tuple[EstimatorState, ...] = ()
    angle_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    angles_deg: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @classmethod
    def of(cls, bundles: tuple[EstimatorState, ...], angle_deg: np.ndarray,
           angles_deg: np.ndarray | None = None) -> JointState:
        counts = np.concatenate([b.counts for b in bundles], axis=1)
        covariance = None
        if all(b.covariance is not None for b in bundles):
            m, n_runs = bundles[0].counts.shape[1], counts.shape[0]
            covariance = np.zeros((n_runs, len(bundles) * m, len(bundles) * m))
            for i, b in enumerate(bundles):
                covariance[:, i * m:(i + 1) * m, i * m:(i + 1) * m] = b.covariance
        history = np.zeros((len(angle_deg), 0)) if angles_deg is None else angles_deg
        return cls(counts, covariance, None, bundles=bundles, angle_deg=angle_deg, angles_deg=history)

    def take(self, runs: np.ndarray) -> JointState:
        return JointState.of(tuple(b.take(runs) for b in self.bundles), self.angle_deg[runs],
                             self.angles_deg[runs])


@dataclass(frozen=True)
class JointEstimator:
    """One ``bundle`` estimator per bundle, run on predictions alone (the load cells do not
    tell the count, see the module docstring), and the measured angle."""

    bundle: Estimator

    @property
    def model(self) -> AgentModel:
        return self.bundle.model

    def initial(self, n_runs: int) -> JointState:
        return JointState.of((self.bundle.initial(n_runs), self.bundle.initial(n_runs)), np.zeros(n_runs))

    def step(self, state: EstimatorState, y: np.ndarray, broadcast_prev: np.ndarray | None) -> JointState:
        """Predict every bundle through its own part of u(t − 1) (eq 18); keep the angle ``y``
        (deg; the last one where it is missing)."""
        if not isinstance(state, JointState):
            raise TypeError("JointEstimator.step needs the JointState of its initial() or last step()")
        unmeasured = np.full(len(y), np.nan)
        n_params = len(self.model.parameter_names)
        bundles = tuple(self.bundle.step(part, unmeasured, None if broadcast_prev is None else
                                         broadcast_prev[:, b * n_params:(b + 1) * n_params])
                        for b, part in enumerate(state.bundles))
        angle = np.where(np.isnan(y), state.angle_deg, y)
        return JointState.of(bundles, angle, np.concatenate([state.angles_deg, angle[:, None]], axis=1))

    def estimated_output(self, state: EstimatorState) -> np.ndarray:
        """The controller's view of the angle: the last one measured."""
        if not isinstance(state, JointState):
            raise TypeError("JointEstimator.estimated_output needs a JointState")
        return state.angle_deg


@dataclass(frozen=True)
class JointPolicy:
    """The cascade of the module docstring: ``bundle`` is the recruitment policy (in units
    of one contracted unit) of each of the two bundles of ``n_units``, the flexor first.
    ``unit_force_N`` is F_c, one contracted unit's calibrated pull; ``angle_integral_gain_per_deg``
    g_I acts while the reference holds a set-point (per degree and control step), on the errors
    within ±``angle_integral_band_deg``."""

    bundle: Policy
    n_units: int
    limb: Limb
    unit_force_N: float
    co_contraction: float = 0.3
    angle_gain_per_deg: float = 0.1
    preview_steps: int = 0
    angle_integral_gain_per_deg: float = 0.03
    angle_integral_band_deg: float = 3.0

    def __post_init__(self):
        if not 0.0 <= self.co_contraction <= 1.0:
            raise ValueError(f"co_contraction must be a fraction in [0, 1], got {self.co_contraction!r}")
        for name in ("angle_gain_per_deg", "angle_integral_gain_per_deg"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        if not self.angle_integral_band_deg > 0:
            raise ValueError("angle_integral_band_deg must be > 0 (inf: every error), got "
                             f"{self.angle_integral_band_deg!r}")
        if not (math.isfinite(self.unit_force_N) and self.unit_force_N > 0):
            raise ValueError(f"unit_force_N must be a finite number > 0, got {self.unit_force_N!r}")
        if isinstance(self.preview_steps, bool) or int(self.preview_steps) != self.preview_steps \
                or self.preview_steps < 0:
            raise ValueError(f"preview_steps must be an integer >= 0, got {self.preview_steps!r}")

    @property
    def model(self) -> AgentModel:
        return self.bundle.model

    def activation(self, angle_deg: np.ndarray, y_ref: np.ndarray, integral: np.ndarray | float = 0.0
                   ) -> np.ndarray:
        """a = τ_h(θ_ref) / (r N F_c) + g (θ_ref − θ) + ``integral``, ``(n_runs,)``."""
        y_ref = np.asarray(y_ref, dtype=float)
        full_pull_N_m = self.limb.moment_arm_m * self.n_units * self.unit_force_N
        return (self.limb.holding_torque_N_m(y_ref) / full_pull_N_m + self.angle_gain_per_deg * (y_ref - angle_deg)
                + integral)

    def targets(self, angle_deg: np.ndarray, y_ref: np.ndarray, integral: np.ndarray | float = 0.0
                ) -> tuple[np.ndarray, np.ndarray]:
        """The counts k_flexor, k_extensor each bundle should have recruited ``(n_runs,)``."""
        a = self.activation(angle_deg, y_ref, integral)
        return tuple(self.n_units * np.clip(self.co_contraction + np.maximum(side, 0.0), 0.0, 1.0)
                     for side in (a, -a))

    def integral(self, angles_deg: np.ndarray, profile: np.ndarray, t: int) -> np.ndarray:
        """g_I Σ (θ_ref − θ_s) over the angles θ_s measured after the step at which the profile
        took the value it holds through step t + L, those within ±``angle_integral_band_deg`` of
        it, clipped to ±1; 0 unless that value is a set-point, held for at least
        :data:`~smamuscle.metrics.WINDOW` steps (the settling window; a sampled sine holds a
        value for two steps at most, at its peaks)."""
        ahead = min(t + self.preview_steps, len(profile) - 1)
        value = profile[ahead]
        if self.angle_integral_gain_per_deg == 0.0 or np.any(profile[t:ahead + 1] != value):
            return np.zeros(len(angles_deg))
        start, end = t, ahead + 1
        while start > 0 and profile[start - 1] == value:
            start -= 1
        while end < len(profile) and profile[end] == value:
            end += 1
        if end - start < metrics.WINDOW:
            return np.zeros(len(angles_deg))
        errors = value - angles_deg[:, angles_deg.shape[1] - min(t - start, angles_deg.shape[1]):]
        near = np.where(np.abs(errors) <= self.angle_integral_band_deg, errors, 0.0)
        return np.clip(self.angle_integral_gain_per_deg * near.sum(axis=1), -1.0, 1.0)

    def choose_from(self, state: EstimatorState, profile: np.ndarray, t: int) -> np.ndarray:
        """The broadcasts of both bundles ``(n_runs, 2 · n_params)`` from the estimate and the
        reference ``profile`` ``(n_steps,)`` at step ``t``: θ_ref is its value L steps ahead
        (the last past its end)."""
        if not isinstance(state, JointState):
            raise TypeError("JointPolicy needs the JointState of a JointEstimator (the measured angle)")
        profile = np.asarray(profile, dtype=float)
        ahead = np.full(len(state.angle_deg), profile[min(t + self.preview_steps, len(profile) - 1)])
        m = self.model.n_states
        targets = self.targets(state.angle_deg, ahead, self.integral(state.angles_deg, profile, t))
        return np.concatenate([self.bundle.choose(state.counts[:, b * m:(b + 1) * m], target)
                               for b, target in enumerate(targets)], axis=1)

    def choose(self, counts: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        raise TypeError("JointPolicy chooses from the whole estimate, the measured angle included: call "
                        "choose_from(state, profile, t) (smamuscle.control.decide does)")

    def predicted_output(self, counts: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        """Not modelled: the cascade predicts counts, not the angle (NaN)."""
        return np.full(len(counts), np.nan)
