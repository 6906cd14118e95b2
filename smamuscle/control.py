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

from dataclasses import dataclass, field

import numpy as np

from .markov import AgentModel

HORIZONS = ("one-step", "K-step")


@dataclass(frozen=True)
class LookAhead:
    """One-step (eq 4-5) or K-step (eq 26-28) look-ahead for ``model``."""

    model: AgentModel
    horizon: str = "one-step"
    _row: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.horizon not in HORIZONS:
            raise ValueError(f"horizon must be one of {HORIZONS}, got {self.horizon!r}")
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
        baseline = (counts * (c @ self.model.A0)).sum(axis=-1)
        g = (counts[:, None, :] * (c @ self.model.parameter_directions)).sum(axis=-1)
        error = np.asarray(y_ref) - baseline
        helpful = np.sign(g) == np.sign(error)[:, None]
        reach = np.where(helpful, g, 0.0).sum(axis=-1)
        p = np.divide(error, reach, out=np.zeros_like(error), where=reach != 0)
        return np.where(helpful, np.clip(p, 0.0, 1.0)[:, None], 0.0)

    def predicted_output(self, counts: np.ndarray, broadcast: np.ndarray) -> np.ndarray:
        """c A(u) N̂ ``(n_runs,)``: the output this policy expects its broadcast to reach
        (one step ahead, or K steps ahead once every delay state has settled)."""
        A = self.model.transition_matrix(broadcast)
        return (counts[:, None, :] * A * self._row[None, :, None]).sum(axis=(-1, -2))
