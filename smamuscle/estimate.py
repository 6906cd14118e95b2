"""Estimators of the state distribution N from the summed output (paper Sec. II-III).

Every estimator works on a leading batch axis of runs and is a pure step:
``state = estimator.step(state, y, broadcast_prev)``, where ``y`` is the measured
force ``(n_runs,)`` and ``broadcast_prev`` the broadcast parameters of the previous
period ``(n_runs, n_params)`` (``None`` at t = 0), from which the estimator's own
model builds A(t-1). The measurement vector is ``z = [y, N_total]`` (eq 2): the
known total count is a zero-variance measurement (end of Sec. II-C).

Singular innovation covariance (docs/physics.md §1, the numerical pitfall). Because
1ᵀA = 1ᵀ, Q·1 = 0 (eq 15) and the filter keeps P·1 = 0 once it holds, so the count
row of S = H P Hᵀ + R is exactly zero and S is singular. We invert S with the
Moore-Penrose pseudo-inverse (eigenvalues below ``PINV_RTOL`` times the largest are
dropped, see :func:`symmetric_pinv`). This is exact, not a regularisation: the count
innovation is identically zero when Σ N̂ = N_total, so the minimum-norm gain ignores
a row that carries no information. After each update N̂ is projected onto
{N ≥ 0, Σ N = N_total} (:func:`project_to_simplex`); P is left as computed.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from .ensemble import transition_covariance
from .markov import AgentModel, dead_mask, with_broadcast_loss

PINV_RTOL = 1e-9
PROCESS_NOISE_CHOICES = ("estimated", "bound")


@dataclass(frozen=True)
class EstimatorState:
    """Estimated counts ``(n_runs, m)`` and covariance ``(n_runs, m, m)`` (or None), and
    the last update's normalised innovation squared ``nis`` ``(n_runs,)`` (Kalman only;
    NaN where the sample was missing)."""

    counts: np.ndarray
    covariance: np.ndarray | None = None
    nis: np.ndarray | None = None

    def take(self, runs: np.ndarray) -> EstimatorState:
        return EstimatorState(self.counts[runs], None if self.covariance is None else self.covariance[runs],
                              None if self.nis is None else self.nis[runs])


def symmetric_pinv(S: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Pseudo-inverse of symmetric PSD matrices ``(..., k, k)`` via eigh.

    Eigenvalues at or below ``PINV_RTOL * max(largest eigenvalue, scale)`` count as
    zero; ``scale`` (the squared range of the outputs) keeps the round-off of an
    all-zero S from being inverted, whatever the output's units.
    """
    w, V = np.linalg.eigh(S)
    cut = PINV_RTOL * np.maximum(np.max(np.abs(w), axis=-1, keepdims=True), scale)
    keep = np.abs(w) > cut
    w_inv = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    return np.einsum("...ik,...k,...jk->...ij", V, w_inv, V)


def project_to_simplex(x: np.ndarray, total: float) -> np.ndarray:
    """Euclidean projection of each row of ``x`` onto {v >= 0, sum v = total}.

    Sort-based algorithm (Held, Wolfe & Crowder 1974; Duchi et al. 2008).
    """
    m = x.shape[-1]
    s = -np.sort(-x, axis=-1)
    cumulative = np.cumsum(s, axis=-1) - total
    ks = np.arange(1, m + 1)
    active = s - cumulative / ks > 0
    rho = m - 1 - np.argmax(active[..., ::-1], axis=-1)
    theta = np.take_along_axis(cumulative, rho[..., None], axis=-1) / (rho[..., None] + 1)
    return np.maximum(x - theta, 0.0)


def process_noise(counts: np.ndarray, A: np.ndarray, choice: str, n_total: float) -> np.ndarray:
    """Q(t) for the prediction: eq 20 (``"estimated"``, N̂ substituted for N in eq 15)
    or the conservative bound (``"bound"``, the erratum of eq 21 in docs/physics.md §1:
    Q_ij = N_total Σ_k A_ik (δ_ij − A_jk))."""
    weights = np.maximum(counts, 0.0) if choice == "estimated" else np.full_like(counts, n_total)
    return transition_covariance(weights, A)


class Estimator(Protocol):
    """What the closed loop needs from an estimator of the counts N̂ of its ``model``'s states."""

    @property
    def model(self) -> AgentModel:
        """The agent model whose states it estimates (or plans on)."""
        ...

    def initial(self, n_runs: int) -> EstimatorState:
        """The estimate before the first sample: every unit relaxed."""
        ...

    def step(self, state: EstimatorState, y: np.ndarray, broadcast_prev: np.ndarray | None) -> EstimatorState:
        """N̂(t|t) from N̂(t−1|t−1), the sample y(t) ``(n_runs,)`` (NaN: dropped) and u(t−1)."""
        ...


@runtime_checkable
class OutputEstimator(Protocol):
    """An estimator with its own view of the output, other than H[0]·N̂ (the joint's, whose
    output is the angle and whose counts are two bundles')."""

    def estimated_output(self, state: EstimatorState) -> np.ndarray: ...


@dataclass(frozen=True)
class PseudoInverse:
    """Algebraic estimate N̂ = H⁺ [y, N_total] (eq 6), projected onto the simplex."""

    model: AgentModel
    n_total: int
    broadcast_loss: float = 0.0      # a known loss, used where it predicts (a dropped sample)

    def initial(self, n_runs: int) -> EstimatorState:
        return EstimatorState(_all_relaxed(self.model, self.n_total, n_runs))

    def step(self, state: EstimatorState, y: np.ndarray, broadcast_prev) -> EstimatorState:
        """Invert the sample; where it is missing (NaN), predict the previous estimate
        through the model's expected transition instead."""
        missing = np.isnan(y)
        z = np.stack([np.where(missing, 0.0, y), np.full_like(y, self.n_total)], axis=-1)
        counts = (z[:, None, :] * np.linalg.pinv(self.model.H)).sum(axis=-1)
        if missing.any():
            predicted = state.counts if broadcast_prev is None else np.einsum(
                "rij,rj->ri", with_broadcast_loss(self.model.transition_matrix(broadcast_prev),
                                                  self.broadcast_loss), state.counts)
            counts = np.where(missing[:, None], predicted, counts)
        return EstimatorState(project_to_simplex(counts, self.n_total))


@dataclass(frozen=True)
class Kalman:
    """The Kalman filter of eq 18-19 with F = A(t) and Q(t), batched over runs.

    Parameters
    ----------
    model : AgentModel
        The controller's agent model; its H is the measurement matrix.
    n_total : int
    process_noise : {"estimated", "bound"}
        Q from eq 20 or from the corrected bound of eq 21.
    unit_output_variance : array (m,)
        r_j, the variance of one unit's force in state j; R_force = Σ_j N̂⁻_j r_j
        (eq 17, with the prediction substituted for N).
    sensor_variance : float
        Variance of additive sensor noise on the force.
    engine : {"numpy", "filterpy"}
        "numpy" is the batched implementation; "filterpy" loops over runs with
        ``filterpy.kalman.KalmanFilter`` (the reference oracle).
    broadcast_loss : float
        A known per-unit probability q of missing a broadcast: the prediction uses
        A_eff = (1 − q) A + q I.
    dead_prior_sd : float
        For a model with dead twins (:func:`~smamuscle.markov.with_dead_units`): the prior
        standard deviation of the dead fraction. The prior mean is no dead unit; P(0)
        moves units between the relaxed state and its dead twin, so the filter learns
        the dead count from the force the recruited units fail to give.
    """

    model: AgentModel
    n_total: int
    process_noise: str = "estimated"
    unit_output_variance: tuple[float, ...] | None = None
    sensor_variance: float = 0.0
    engine: str = "numpy"
    broadcast_loss: float = 0.0
    dead_prior_sd: float = 0.0

    def __post_init__(self):
        if self.process_noise not in PROCESS_NOISE_CHOICES:
            raise ValueError(f"process_noise must be one of {PROCESS_NOISE_CHOICES}, "
                             f"got {self.process_noise!r}")
        if self.engine not in ("numpy", "filterpy"):
            raise ValueError(f"engine must be 'numpy' or 'filterpy', got {self.engine!r}")
        r = self.unit_output_variance
        if r is not None and (len(r) != self.model.n_states or min(r) < 0):
            raise ValueError(f"unit_output_variance needs {self.model.n_states} values >= 0")
        if self.sensor_variance < 0:
            raise ValueError("sensor_variance must be >= 0")
        if self.dead_prior_sd < 0 or (self.dead_prior_sd and not dead_mask(self.model).any()):
            raise ValueError("dead_prior_sd must be >= 0, and needs a model with dead twins "
                             "(smamuscle.markov.with_dead_units)")

    def initial(self, n_runs: int) -> EstimatorState:
        m = self.model.n_states
        P = np.zeros((n_runs, m, m))
        if self.dead_prior_sd:              # the relaxed state (0) and its dead twin (m/2) share N_total
            twin, v = m // 2, (self.dead_prior_sd * self.n_total) ** 2
            P[:, 0, 0] = P[:, twin, twin] = v
            P[:, 0, twin] = P[:, twin, 0] = -v
        return EstimatorState(_all_relaxed(self.model, self.n_total, n_runs), P)

    def pinv(self, S: np.ndarray) -> np.ndarray:
        """The innovation covariance's pseudo-inverse, scaled to this model's output range."""
        return symmetric_pinv(S, scale=(self.n_total * max(np.max(np.abs(self.model.force_row)), 1e-300)) ** 2)

    def measurement_covariance(self, predicted_counts: np.ndarray) -> np.ndarray:
        """R(t) (n_runs, 2, 2): eq 17 for the force row, zero for the count row."""
        r = np.zeros(self.model.n_states) if self.unit_output_variance is None \
            else np.asarray(self.unit_output_variance)
        R = np.zeros(predicted_counts.shape[:-1] + (2, 2))
        R[..., 0, 0] = (np.maximum(predicted_counts, 0.0) * r).sum(axis=-1) + self.sensor_variance
        return R

    def step(self, state: EstimatorState, y: np.ndarray, broadcast_prev) -> EstimatorState:
        x, P = state.counts, state.covariance
        A_prev = None if broadcast_prev is None else with_broadcast_loss(
            self.model.transition_matrix(broadcast_prev), self.broadcast_loss)       # a known loss
        if A_prev is not None:
            Q = process_noise(x, A_prev, self.process_noise, self.n_total)
        missing = np.isnan(y)                    # a dropped sample: predict only (eq 18, no eq 19)
        z = np.stack([np.where(missing, 0.0, y), np.full_like(y, self.n_total, dtype=float)], axis=-1)
        if A_prev is not None:  # eq 18
            x_pred = np.einsum("rij,rj->ri", A_prev, x)
            P_pred = A_prev @ P @ A_prev.transpose(0, 2, 1) + Q
        else:
            x_pred, P_pred = x, P
        if self.engine == "filterpy":
            nis = self.innovation_squared(x_pred, P_pred, z)
            x, P = _filterpy_steps(x, P, z, A_prev, None if A_prev is None else Q, self, missing)
        else:
            x_new, P_new, nis = _update(x_pred, P_pred, z, self.model.H, self.measurement_covariance(x_pred),
                                        self.pinv)
            x, P = (x_new, P_new) if not missing.any() else (
                np.where(missing[:, None], x_pred, x_new), np.where(missing[:, None, None], P_pred, P_new))
        return EstimatorState(project_to_simplex(x, self.n_total), P, np.where(missing, np.nan, nis))

    def innovation_squared(self, x, P, z) -> np.ndarray:
        """NIS ν S⁺ ν of the update from the prediction (x, P): about 1 per informative
        measurement row when the filter's model is right (only the force row carries
        information; the count row is exact)."""
        H = self.model.H
        nu = z - (x[:, None, :] * H).sum(axis=-1)
        S = H @ P @ H.T + self.measurement_covariance(x)
        return np.einsum("ri,rij,rj->r", nu, self.pinv(S), nu)


@dataclass(frozen=True)
class LaggedState(EstimatorState):
    """The estimate now (``counts``, ``covariance``: predicted forward), the estimate at the
    time of the last measurement (``at_measurement``) and the broadcasts since, oldest
    first (``since``, ``(n_runs, k, n_params)``, k ≤ latency)."""

    at_measurement: EstimatorState = field(default_factory=lambda: EstimatorState(np.zeros((0, 0))))
    since: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))

    def take(self, runs: np.ndarray) -> LaggedState:
        now = EstimatorState.take(self, runs)
        return LaggedState(now.counts, now.covariance, now.nis, at_measurement=self.at_measurement.take(runs),
                           since=self.since[runs])


@dataclass(frozen=True)
class LatencyCompensated:
    """An estimator for a measurement ``latency`` control periods old: ``inner`` filters
    the state at the measurement's time, then the estimate is predicted forward through
    the broadcasts sent since (eq 18 without the update), which is what the policy needs."""

    inner: PseudoInverse | Kalman
    latency: int

    @property
    def model(self) -> AgentModel:
        return self.inner.model

    @property
    def n_total(self) -> int:
        return self.inner.n_total

    def initial(self, n_runs: int) -> LaggedState:
        start = self.inner.initial(n_runs)
        none_yet = np.zeros((n_runs, 0, len(self.model.parameter_names)))
        return LaggedState(start.counts, start.covariance, at_measurement=start, since=none_yet)

    def step(self, state: EstimatorState, y: np.ndarray, broadcast_prev) -> LaggedState:
        assert isinstance(state, LaggedState), "LatencyCompensated.step takes the state its initial() gave"
        since = state.since if broadcast_prev is None else np.concatenate(
            [state.since, np.asarray(broadcast_prev, dtype=float)[:, None, :]], axis=1)
        lagged = state.at_measurement
        if since.shape[1] > self.latency:            # y is of the time after since[:, 0] was sent
            lagged = self.inner.step(lagged, y, since[:, 0])
            since = since[:, 1:]
        elif broadcast_prev is None:                  # the first sample: the initial state
            lagged = self.inner.step(lagged, y, None)
        now = lagged
        for k in range(since.shape[1]):
            now = predict(self.inner, now, since[:, k])
        return LaggedState(now.counts, now.covariance, lagged.nis, at_measurement=lagged, since=since)


def predict(estimator, state: EstimatorState, broadcast) -> EstimatorState:
    """Eq 18 alone: the expected counts (and, for a Kalman filter, covariance) one period on."""
    A = with_broadcast_loss(estimator.model.transition_matrix(broadcast), estimator.broadcast_loss)
    x = np.einsum("rij,rj->ri", A, state.counts)
    if state.covariance is None:
        return EstimatorState(x)
    Q = process_noise(state.counts, A, estimator.process_noise, estimator.n_total)
    return EstimatorState(x, A @ state.covariance @ A.transpose(0, 2, 1) + Q)


def _update(x, P, z, H, R, pinv):
    """Eq 19 with the Joseph form, exactly as filterpy's KalmanFilter.update; also the
    update's NIS ν S⁺ ν from the same S⁺ (:meth:`Kalman.innovation_squared`)."""
    PHT = P @ H.T
    S_pinv = pinv(H @ PHT + R)
    gain = PHT @ S_pinv
    nu = z - (x[:, None, :] * H).sum(axis=-1)
    x = x + np.einsum("rij,rj->ri", gain, nu)
    I_KH = np.eye(x.shape[-1]) - gain @ H
    P = I_KH @ P @ I_KH.transpose(0, 2, 1) + gain @ R @ gain.transpose(0, 2, 1)
    return x, P, np.einsum("ri,rij,rj->r", nu, S_pinv, nu)


def _filterpy_steps(x, P, z, A_prev, Q, kalman: Kalman, missing):
    """The same step as a plain per-run loop around filterpy.kalman.KalmanFilter."""
    from filterpy.kalman import KalmanFilter  # lazy: importing filterpy costs ~1 s

    m, H = kalman.model.n_states, kalman.model.H
    kf = KalmanFilter(dim_x=m, dim_z=2)
    kf.inv = kalman.pinv
    x_out, P_out = np.empty_like(x), np.empty_like(P)
    for r in range(x.shape[0]):
        kf.x, kf.P = x[r][:, None].copy(), P[r].copy()
        if A_prev is not None:
            kf.predict(F=A_prev[r], Q=Q[r])
        if not missing[r]:
            kf.update(z[r][:, None], R=kalman.measurement_covariance(kf.x[:, 0]), H=H)
        x_out[r], P_out[r] = kf.x[:, 0], kf.P
    return x_out, P_out


def _all_relaxed(model: AgentModel, n_total: int, n_runs: int) -> np.ndarray:
    counts = np.zeros((n_runs, model.n_states))
    counts[:, 0] = n_total
    return counts


def dead_fraction(model: AgentModel, counts: np.ndarray) -> np.ndarray | None:
    """The estimated fraction of dead units ``(...,)`` from counts ``(..., m)`` of a model
    with dead twins (:func:`~smamuscle.markov.with_dead_units`); None for other models."""
    dead = dead_mask(model)
    if not dead.any():
        return None
    return counts[..., dead].sum(axis=-1) / counts.sum(axis=-1)


def with_engine(estimator, engine: str):
    """The same estimator on another engine (Kalman only)."""
    if isinstance(estimator, LatencyCompensated):
        return replace(estimator, inner=with_engine(estimator.inner, engine))
    return replace(estimator, engine=engine) if isinstance(estimator, Kalman) else estimator


def compensating(estimator: PseudoInverse | Kalman, latency: int) -> Estimator:
    """``estimator``, compensated for a known measurement latency (unchanged if 0)."""
    return LatencyCompensated(estimator, latency) if latency else estimator
