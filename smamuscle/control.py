"""Look-ahead policies: choose the broadcast so the expected output hits y_ref.

For any agent model, A(u) = A0 + Σ_k u_k D_k is affine in the broadcast
probabilities, so a predicted output row c (the force row of H for the one-step
look-ahead, eq 4-5; of H* = H A0^(K-1) for the K-step look-ahead, eq 26-28) gives

    c A(u) N̂ = c A0 N̂ + Σ_k u_k g_k,   g_k = c D_k N̂.

With e = y_ref − c A0 N̂, the policy uses only the transitions that move the
output towards y_ref (sign(g_k) = sign(e)) and gives them one common probability
p = clip(e / Σ g_k, 0, 1); the others get 0. When |e| ≤ Σ g_k the expected output
equals y_ref exactly. For the two-state model this is the closed form of
docs/physics.md §1:
p_RC = clip((y_ref − N̂_C)/N̂_R, 0, 1) below the reference, p_CR =
clip((N̂_C − y_ref)/N̂_C, 0, 1) above it.
"""
from __future__ import annotations

import functools
import itertools
import statistics
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from .ensemble import transition_covariance
from .markov import AgentModel, with_broadcast_loss

if TYPE_CHECKING:
    from .estimate import EstimatorState

HORIZONS = ("one-step", "K-step")
#: relative round-off: expected counts below this fraction of the ensemble are not units
MASS_ROUND_OFF = 1e-9


def expected_counts(model: AgentModel, counts: np.ndarray, broadcast: np.ndarray,
                    broadcast_loss: float = 0.0) -> np.ndarray:
    """A(u) N̂ ``(n_runs, m)`` (eq 13): where a broadcast is expected to move the units."""
    A = with_broadcast_loss(model.transition_matrix(broadcast), broadcast_loss)
    return (A * counts[:, None, :]).sum(axis=-1)


def output_moment_rows(model: AgentModel, row: np.ndarray, broadcast_loss: float = 0.0):
    """The pieces of c A(u) N and c Q(u) cᵀ (eq 15), both polynomial in u since A(u) = A0 + Σ u_k D_k
    (with a broadcast loss q, A0 → (1 − q) A0 + q I and D → (1 − q) D): b0 = c A0 and
    e = c D_k ``(P, m)``, s0 = c² A0 and f = c² D_k, so that c Q(u) cᵀ =
    Σ_j N_j [s0 + u·f − (b0 + u·e)²]_j."""
    q, c = broadcast_loss, np.asarray(row, dtype=float)
    A0 = (1.0 - q) * model.A0 + q * np.eye(model.n_states)
    D = (1.0 - q) * model.parameter_directions
    return c @ A0, c @ D, (c ** 2) @ A0, (c ** 2) @ D


def expected_output(model: AgentModel, row: np.ndarray, counts: np.ndarray, broadcast: np.ndarray,
                    broadcast_loss: float = 0.0) -> np.ndarray:
    """c A(u) N̂ ``(n_runs,)`` for the output row c: the output a broadcast is expected to reach."""
    A = with_broadcast_loss(model.transition_matrix(broadcast), broadcast_loss)
    return (counts[:, None, :] * A * np.asarray(row, dtype=float)[None, :, None]).sum(axis=(-1, -2))


class Policy(Protocol):
    """What the closed loop needs from a policy: the broadcast for the estimated counts."""

    @property
    def model(self) -> AgentModel:
        """The agent model whose states it estimates (or plans on)."""
        ...

    def choose(self, counts: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        """The broadcast ``(n_runs, n_params)`` for counts N̂ ``(n_runs, m)`` and y_ref ``(n_runs,)``."""
        ...

    def predicted_output(self, counts: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        """c·A(u)·N̂ ``(n_runs,)``: the output the policy expects ``broadcast`` to reach."""
        ...


@runtime_checkable
class StatePolicy(Protocol):
    """A policy that chooses from the whole estimate, not the counts alone (the joint's
    cascade, :class:`~smamuscle.joint_control.JointPolicy`, needs the measured angle), and
    from the whole reference profile, a planned trajectory known in advance: it may aim
    ahead, or act on how long the reference has held still."""

    def choose_from(self, state: EstimatorState, profile: np.ndarray, t: int) -> np.ndarray:
        """The broadcast at step ``t`` of the reference ``profile`` ``(n_steps,)``."""
        ...


def decide(policy: Policy, state: EstimatorState, y_ref: np.ndarray, t: int) -> np.ndarray:
    """The broadcast of ``policy`` at step ``t`` for the estimate ``state``, from the reference
    profile ``y_ref`` ``(n_steps,)``: its value at t, or the profile itself for a
    :class:`StatePolicy`."""
    if isinstance(policy, StatePolicy):
        return policy.choose_from(state, y_ref, t)
    return policy.choose(state.counts, np.full(len(state.counts), y_ref[t]))


@dataclass(frozen=True)
class LookAhead:
    """One-step (eq 4-5) or K-step (eq 26-28) look-ahead for ``model``.

    A known ``broadcast_loss`` q (each unit misses a broadcast with probability q and
    stays) is folded in: the units move by (1 − q) A(u) + q I, so the expected output is
    (1 − q) c A(u) N̂ + q c N̂ and every broadcast probability reaches (1 − q) as far.
    """

    model: AgentModel
    horizon: str = "one-step"
    broadcast_loss: float = 0.0
    _row: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.horizon not in HORIZONS:
            raise ValueError(f"horizon must be one of {HORIZONS}, got {self.horizon!r}")
        if not 0.0 <= self.broadcast_loss < 1.0:
            raise ValueError(f"broadcast_loss must be a probability in [0, 1), got {self.broadcast_loss}")
        H = self.model.H if self.horizon == "one-step" else self.model.H_star
        object.__setattr__(self, "_row", H[0])

    @property
    def output_row(self) -> np.ndarray:
        """c: the row whose expected value is steered to y_ref."""
        return self._row.copy()

    def choose(self, counts: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        """Broadcast parameters ``(n_runs, n_params)`` from estimates ``(n_runs, m)``."""
        c = self._row
        # elementwise products summed per row: results never depend on the batch size
        q = self.broadcast_loss
        baseline = (counts * (c @ self.model.A0)).sum(axis=-1)
        g = (counts[:, None, :] * (c @ self.model.parameter_directions)).sum(axis=-1)
        if q:
            baseline = (1.0 - q) * baseline + q * (counts * c).sum(axis=-1)
            g = (1.0 - q) * g
        error = np.asarray(y_ref) - baseline
        helpful = np.sign(g) == np.sign(error)[:, None]
        reach = np.where(helpful, g, 0.0).sum(axis=-1)
        p = np.divide(error, reach, out=np.zeros_like(error), where=reach != 0)
        return np.where(helpful, np.clip(p, 0.0, 1.0)[:, None], 0.0)

    def predicted_output(self, counts: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        """c A(u) N̂ ``(n_runs,)``: the output this policy expects its broadcast to reach
        (one step ahead, or K steps ahead once every delay state has settled)."""
        return expected_output(self.model, self._row, counts, broadcast, self.broadcast_loss)


@dataclass(frozen=True)
class MeanSquare:
    """Variance-aware K-step look-ahead (minimum mean-square error): the broadcast u that
    minimises E[(y(t+K) − y_ref)²] = (c A(u) N̂ − y_ref)² + w · c Q(u) cᵀ.

    ``c`` = H*[0] (eq 28), and Q(u) is eq 15 with N̂ for N: the multinomial variance of the
    one random step; the K − 1 steps after it are forced, so it reaches y(t+K) unchanged.
    Both terms are quadratic in u (A is affine in u, eq 3), so the minimum over the box
    [0, 1]^P is found exactly: on every face of the box (each parameter free, 0 or 1) the
    stationary point of the restricted quadratic, if it is a minimum inside the face;
    faces with fewer transitions come first, so ties go to the sparser broadcast. With
    ``variance_weight`` w = 0 this is :class:`LookAhead`'s K-step choice.
    """

    model: AgentModel
    variance_weight: float = 1.0
    broadcast_loss: float = 0.0
    _faces: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not (np.isfinite(self.variance_weight) and self.variance_weight >= 0):
            raise ValueError(f"variance_weight must be a finite number >= 0, got {self.variance_weight}")
        if not 0.0 <= self.broadcast_loss < 1.0:
            raise ValueError(f"broadcast_loss must be a probability in [0, 1), got {self.broadcast_loss}")
        P = len(self.model.parameter_names)
        faces = sorted(itertools.product((0.0, 1.0, None), repeat=P),
                       key=lambda f: (sum(v is not None and v > 0 for v in f) + sum(v is None for v in f),
                                      sum(v is None for v in f)))
        object.__setattr__(self, "_faces", tuple(faces))

    @property
    def output_row(self) -> np.ndarray:
        return self.model.H_star[0].copy()

    def _quadratic(self, counts: np.ndarray, y_ref: np.ndarray):
        """J(u) = uᵀ M u + 2 bᵀ u + const per run: M ``(R, P, P)``, b ``(R, P)``, and J's parts."""
        w = self.variance_weight
        b0, e, s0, f = output_moment_rows(self.model, self.output_row, self.broadcast_loss)
        N = np.maximum(counts, 0.0)
        mean0 = (counts * b0).sum(axis=-1)
        g = (counts[:, None, :] * e).sum(axis=-1)                        # (R, P)
        error = mean0 - np.asarray(y_ref, dtype=float)
        M = g[:, :, None] * g[:, None, :] - w * np.einsum("rk,pk,qk->rpq", N, e, e)
        b = error[:, None] * g + 0.5 * w * ((N[:, None, :] * (f - 2 * b0 * e)[None]).sum(axis=-1))
        const = error ** 2 + w * (N * (s0 - b0 ** 2)).sum(axis=-1)
        return M, b, const

    def objective(self, counts: np.ndarray, y_ref: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        """E[(y(t+K) − y_ref)²] under the model, per run, for ``broadcast`` ``(R, P)``."""
        M, b, const = self._quadratic(counts, y_ref)
        u = np.asarray(broadcast, dtype=float)
        return np.einsum("rp,rpq,rq->r", u, M, u) + 2 * (b * u).sum(axis=-1) + const

    def choose(self, counts: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        M, b, const = self._quadratic(counts, y_ref)
        n_runs, P = b.shape
        best_u, best_J = np.zeros((n_runs, P)), np.full(n_runs, np.inf)
        for face in self._faces:
            free = [p for p, v in enumerate(face) if v is None]
            u = np.tile([0.0 if v is None else v for v in face], (n_runs, 1))
            ok = np.ones(n_runs, dtype=bool)
            if free:
                fixed = [p for p in range(P) if p not in free]
                Mff = M[:, free][:, :, free]
                rhs = -(b[:, free] + np.einsum("rij,rj->ri", M[:, free][:, :, fixed], u[:, fixed]))
                eig = np.linalg.eigvalsh(Mff)
                ok = eig.min(axis=-1) > 1e-12 * np.maximum(np.abs(eig).max(axis=-1), 1e-300)
                solution = np.linalg.solve(np.where(ok[:, None, None], Mff, np.eye(len(free))), rhs[..., None])[..., 0]
                u[:, free] = solution
                ok &= np.all((solution >= 0.0) & (solution <= 1.0), axis=-1)
            J = np.einsum("rp,rpq,rq->r", u, M, u) + 2 * (b * u).sum(axis=-1) + const
            margin = 1e-12 * np.maximum(np.abs(np.where(np.isfinite(best_J), best_J, 0.0)), 1.0)
            better = ok & (best_J - margin > J)
            best_u[better], best_J[better] = u[better], J[better]
        return best_u

    def predicted_output(self, counts: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        """c A(u) N̂: the output K steps on that this broadcast aims at."""
        return expected_output(self.model, self.output_row, counts, broadcast, self.broadcast_loss)


@dataclass(frozen=True)
class Cautious:
    """Overshoot-aware K-step look-ahead: aim below y_ref when an overshoot could not be
    undone at once.

    Units just switched on sit in the forced delay states (C1..C_dh of Fig. 4), from which
    no broadcast can switch them off. An overshoot made now can therefore be corrected only
    at the first step h at which some unit (by the predicted means A0^(h-1) A(u) N̂) sits
    in a state with a transition back, W = h − 1 steps later than an undershoot, which
    the next step corrects. Costing each unit of miss 1 below and 1 + βW above (β =
    ``overshoot_weight``), the cheapest aim is the newsvendor quantile: the settled output
    c A(u) N̂ should overshoot with probability 1 / (2 + βW), so the broadcast is the
    K-step look-ahead's direction with the probability p at which

        c A(u) N̂ + κ sqrt(c Q(u) cᵀ) = y_ref  (− κ when lowering),   κ = Φ⁻¹(1 − 1 / (2 + βW)),

    c = H*[0] (eq 28), Q of eq 15. Squared, both sides are quadratic in p, so p is the
    smaller root of a quadratic, or 1 when even p = 1 keeps the aim short of y_ref. With
    βW = 0 (κ = 0) this is exactly the K-step look-ahead.
    """

    model: AgentModel
    overshoot_weight: float = 1.0
    broadcast_loss: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.overshoot_weight) and self.overshoot_weight >= 0):
            raise ValueError(f"overshoot_weight must be a finite number >= 0, got {self.overshoot_weight}")
        if not 0.0 <= self.broadcast_loss < 1.0:
            raise ValueError(f"broadcast_loss must be a probability in [0, 1), got {self.broadcast_loss}")

    @functools.cached_property
    def _look_ahead(self) -> LookAhead:
        return LookAhead(self.model, "K-step", self.broadcast_loss)

    @property
    def output_row(self) -> np.ndarray:
        return self.model.H_star[0].copy()

    def wait(self, counts: np.ndarray, broadcast: np.ndarray, raising: np.ndarray) -> np.ndarray:
        """W ``(n_runs,)``: steps after the next one before some units (predicted mean) sit in
        a state whose controlled transition moves the settled output back (down if
        ``raising``, else up); at most K − 1, the longest forced chain."""
        m = self.model
        back = self.output_row @ m.parameter_directions        # (P, m): output change of a unit moved from j
        can_lower, can_raise = (back < 0).any(axis=0), (back > 0).any(axis=0)       # (m,) per state
        able = np.where(np.asarray(raising)[:, None], can_lower, can_raise)
        N = expected_counts(m, counts, broadcast, self.broadcast_loss)
        K, A0 = m.K, m.A0
        wait = np.full(len(counts), -1)
        for h in range(K):
            found = (wait < 0) & ((N * able).sum(axis=-1) > MASS_ROUND_OFF * np.abs(counts).sum(axis=-1))
            wait[found] = h
            N = N @ A0.T
        return np.where(wait < 0, K - 1, wait)

    @functools.cached_property
    def _margins(self) -> np.ndarray:
        return np.array([statistics.NormalDist().inv_cdf(1.0 - 1.0 / (2.0 + self.overshoot_weight * w))
                         for w in range(self.model.K)])

    def margin(self, wait: np.ndarray) -> np.ndarray:
        """κ = Φ⁻¹(1 − 1 / (2 + βW)): the spreads the aim keeps below (or above) y_ref."""
        return self._margins[wait]

    def choose(self, counts: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        u = self._look_ahead.choose(counts, y_ref)
        b0, e_, s0, f = output_moment_rows(self.model, self.output_row, self.broadcast_loss)
        error = np.asarray(y_ref, dtype=float) - (counts * b0).sum(axis=-1)
        direction = (u > 0).astype(float)
        kappa = self.margin(self.wait(counts, u, error > 0))
        # along u = p d: mean error e − p r and variance v0 + v1 p + v2 p² (eq 15, quadratic in A)
        e_, f = direction @ e_, direction @ f                                     # (R, m)
        N = np.maximum(counts, 0.0)
        v0, v1, v2 = (N * (s0 - b0 ** 2)).sum(-1), (N * (f - 2 * b0 * e_)).sum(-1), -(N * e_ ** 2).sum(-1)
        e, r = np.abs(error), np.abs((counts * e_).sum(-1))
        k2 = kappa ** 2
        a, b, c0 = r ** 2 - k2 * v2, -(2 * e * r + k2 * v1), e ** 2 - k2 * v0   # a p² + b p + c0 = 0
        disc = b ** 2 - 4 * a * c0
        root = np.divide(2 * c0, -b + np.sqrt(np.maximum(disc, 0.0)), out=np.zeros_like(a), where=-b > 0)
        slack = MASS_ROUND_OFF * np.maximum(e ** 2, 1.0)
        short_at_1 = (e >= r) & (a + b + c0 >= -slack)   # even p = 1 leaves the aim short of y_ref
        p = np.where(short_at_1 | (disc < 0), 1.0, np.where(c0 > 0, np.clip(root, 0.0, 1.0), 0.0))
        return np.where((kappa > 0)[:, None], direction * p[:, None], u)

    def predicted_output(self, counts: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        """c A(u) N̂: the output K steps on that this broadcast aims at (short of y_ref by κ spreads)."""
        return expected_output(self.model, self.output_row, counts, broadcast, self.broadcast_loss)


@dataclass(frozen=True)
class RecedingHorizon:
    """Receding-horizon stochastic MPC with a rollout: the first broadcast is searched exactly
    on a grid (each parameter alone at ``levels`` + 1 probabilities, the others 0), the plan
    then follows the K-step look-ahead on the predicted mean counts for ``horizon`` − 1
    steps, and the first broadcast with the least cost is applied.

    Cost: Σ_{h=1..H} [(c μ_h − y_ref)² + w · c Σ_h cᵀ] + λ Σ_k u_k with c = H*[0] (the
    output once the delays settle; costing the actual output's transients instead made
    it slower), the means and covariances predicted as in the Kalman filter
    (μ_{h+1} = A μ_h, Σ_{h+1} = A Σ_h Aᵀ + Q(μ_h, A), eq 15 and 18).
    """

    model: AgentModel
    horizon: int = 5
    variance_weight: float = 0.3
    transition_weight: float = 0.0
    levels: int = 40
    broadcast_loss: float = 0.0
    chunk_runs: int = 512

    def __post_init__(self):
        if not isinstance(self.horizon, int) or self.horizon < self.model.K:
            raise ValueError(f"the MPC horizon (parameter mpc_horizon) must be an integer >= K = {self.model.K}, "
                             f"the look-ahead's, got {self.horizon}")
        for name in ("variance_weight", "transition_weight"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be a finite number >= 0")

    @functools.cached_property
    def candidates(self) -> np.ndarray:
        """The first broadcasts searched ``(C, P)``."""
        P = len(self.model.parameter_names)
        levels = np.linspace(0.0, 1.0, self.levels + 1)[1:]
        rows = [np.zeros(P)] + [np.eye(P)[p] * level for p in range(P) for level in levels]
        return np.array(rows)

    @functools.cached_property
    def _rollout(self) -> LookAhead:
        return LookAhead(self.model, "K-step", self.broadcast_loss)

    def cost(self, counts: np.ndarray, y_ref: np.ndarray, first: np.ndarray) -> np.ndarray:
        """The plan's cost per run and candidate ``(R, C)`` for first broadcasts ``(C, P)``."""
        q, m = self.broadcast_loss, self.model.n_states
        row = self.model.H_star[0]
        R, C = counts.shape[0], first.shape[0]
        y = np.repeat(np.asarray(y_ref, dtype=float), C)
        A = with_broadcast_loss(self.model.transition_matrix(first), q)                 # (C, m, m)
        A = np.broadcast_to(A, (R, C, m, m)).reshape(R * C, m, m)
        mean = np.repeat(counts, C, axis=0)
        cov = np.zeros((R * C, m, m))
        total = self.transition_weight * np.tile(first.sum(axis=-1), R)
        for h in range(self.horizon):
            if h:
                A = with_broadcast_loss(self.model.transition_matrix(self._rollout.choose(mean, y)), q)
            cov = A @ cov @ A.transpose(0, 2, 1) + transition_covariance(np.maximum(mean, 0.0), A)
            mean = np.einsum("rij,rj->ri", A, mean)
            total = total + ((mean * row).sum(axis=-1) - y) ** 2 + self.variance_weight * np.einsum(
                "i,rij,j->r", row, cov, row)
        return total.reshape(R, C)

    def choose(self, counts: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        out = np.empty((counts.shape[0], len(self.model.parameter_names)))
        y_ref = np.broadcast_to(np.asarray(y_ref, dtype=float), counts.shape[:1])
        for start in range(0, counts.shape[0], self.chunk_runs):
            rows = slice(start, start + self.chunk_runs)
            out[rows] = self.candidates[np.argmin(self.cost(counts[rows], y_ref[rows], self.candidates), axis=1)]
        return out

    def predicted_output(self, counts: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        """c A(u) N̂ with c = H*[0]: where the applied broadcast leads once the delays settle."""
        return expected_output(self.model, self.model.H_star[0], counts, broadcast, self.broadcast_loss)
