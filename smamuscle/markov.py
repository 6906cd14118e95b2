"""Agent state machines: states, broadcast parameters, forced transitions, output H.

An agent model is a finite-state machine shared by every unit of the ensemble
(paper Sec. II). The central controller broadcasts a small vector of probabilities
``u`` (for example ``u = (p_RC, p_CR)``); every controlled transition ``j -> i``
fires with its probability ``u_k`` and the rest of column ``j`` stays put. Forced
transitions (the refractory delay states of Fig. 4) fire with probability one.
The result is the column-stochastic matrix ``A(u)`` of eq 3,
``A_ij = P(next = i | now = j)``.

The output matrix ``H`` has two rows: the force row (force of one unit in each
state, in units of one contracted unit's force) and the count row of ones (eq 2).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

COLUMN_SUM_TOLERANCE = 1e-9


@dataclass(frozen=True)
class AgentModel:
    """A finite-state agent with broadcast-controlled and forced transitions.

    Parameters
    ----------
    state_names : tuple of str
        The m states, in the order used by every count vector.
    controlled : tuple of (str, str, str)
        ``(parameter_name, from_state, to_state)``: the transition fires with the
        broadcast probability of that parameter. Parameters may be shared.
    forced : tuple of (str, str)
        ``(from_state, to_state)`` transitions that fire with probability one.
    force_row : tuple of float
        Output of one unit in each state (first row of H, eq 22/24).
    heater_states : tuple of str
        States in which the unit's heater is on (used by the physics plant).
    """

    state_names: tuple[str, ...]
    controlled: tuple[tuple[str, str, str], ...]
    forced: tuple[tuple[str, str], ...]
    force_row: tuple[float, ...]
    heater_states: tuple[str, ...] = ()
    name: str = "agent"
    _base: np.ndarray = field(init=False, repr=False, compare=False)
    _directions: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        index = {s: i for i, s in enumerate(self.state_names)}
        if len(index) != len(self.state_names) or not self.state_names:
            raise ValueError(f"state_names must be unique and non-empty, got {self.state_names}")
        if len(self.force_row) != self.n_states:
            raise ValueError(f"force_row has {len(self.force_row)} entries for "
                             f"{self.n_states} states; give one force per state")
        if not np.all(np.isfinite(self.force_row)):
            raise ValueError(f"force_row must be finite, got {self.force_row}")
        used = [s for _, a, b in self.controlled for s in (a, b)]
        used += [s for pair in self.forced for s in pair] + list(self.heater_states)
        unknown = sorted(set(used) - set(index))
        if unknown:
            raise ValueError(f"unknown states {unknown}; known states are {self.state_names}")
        sources = [a for a, _ in self.forced]
        if len(set(sources)) != len(sources) or set(sources) & {a for _, a, _ in self.controlled}:
            raise ValueError("a state may have one forced transition and then no controlled ones")
        base = np.eye(self.n_states)
        for a, b in self.forced:
            base[:, index[a]] = 0.0
            base[index[b], index[a]] = 1.0
        directions = np.zeros((len(self.parameter_names), self.n_states, self.n_states))
        for name, a, b in self.controlled:
            k, j, i = self.parameter_names.index(name), index[a], index[b]
            directions[k, i, j] += 1.0
            directions[k, j, j] -= 1.0
        object.__setattr__(self, "_base", base)
        object.__setattr__(self, "_directions", directions)

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Broadcast parameter names, in order of first appearance."""
        return tuple(dict.fromkeys(name for name, _, _ in self.controlled))

    @property
    def H(self) -> np.ndarray:
        """Output matrix (2, m): force row and count row (eq 22, 24)."""
        return np.vstack([self.force_row, np.ones(self.n_states)])

    @property
    def heater_mask(self) -> np.ndarray:
        """Boolean (m,) array, True where the heater is on."""
        return np.isin(self.state_names, self.heater_states)

    def transition_matrix(self, params: np.ndarray) -> np.ndarray:
        """A(u) for broadcast parameters ``params`` of shape (..., n_params) (eq 3, 23, 25)."""
        params = np.asarray(params, dtype=float)
        if params.shape[-1:] != (len(self.parameter_names),):
            raise ValueError(f"expected {len(self.parameter_names)} broadcast parameters "
                             f"{self.parameter_names}, got shape {params.shape}")
        if not np.all((params >= 0) & (params <= 1)):
            raise ValueError("broadcast probabilities must lie in [0, 1]")
        A = self._base + (params[..., :, None, None] * self._directions).sum(axis=-3)
        return validate_transition_matrix(A, self.n_states)

    @property
    def parameter_directions(self) -> np.ndarray:
        """D (n_params, m, m) with A(u) = A0 + Σ_k u_k D_k."""
        return self._directions.copy()

    @property
    def support(self) -> np.ndarray:
        """(m, D) int array: the states reachable from each state, the stay first."""
        pattern = (self._base + np.abs(self._directions).sum(axis=0)) != 0
        rows = [[j] + [i for i in np.flatnonzero(pattern[:, j]) if i != j]
                for j in range(self.n_states)]
        width = max(len(r) for r in rows)
        # padding repeats the last state; it is never drawn since the row's mass is 1
        return np.array([r + r[-1:] * (width - len(r)) for r in rows])

    @property
    def A0(self) -> np.ndarray:
        """A with every broadcast probability zero (eq 26)."""
        return self._base.copy()

    @property
    def K(self) -> int:
        """Smallest K with H A0^(K-1) = H A0^K: K-1 steps settle every output (eq 26-29)."""
        H, A0 = self.H, self._base
        for K in range(1, self.n_states + 2):
            if np.allclose(H @ np.linalg.matrix_power(A0, K - 1),
                           H @ np.linalg.matrix_power(A0, K), atol=1e-12, rtol=0):
                return K
        raise ValueError("outputs never settle under A0: the forced transitions form a "
                         "cycle; every forced chain must end in a state that holds")

    @property
    def H_star(self) -> np.ndarray:
        """H* = H A0^(K-1), the settled-output matrix of the K-step look-ahead (eq 28-29)."""
        return self.H @ np.linalg.matrix_power(self._base, self.K - 1)


def with_broadcast_loss(A: np.ndarray, q: float) -> np.ndarray:
    """A_eff = (1 − q) A + q I: a unit that misses the broadcast (probability q) stays."""
    return A if not q else (1.0 - q) * A + q * np.eye(A.shape[-1])


#: the suffix of a dead twin's state name (:func:`with_dead_units`)
DEAD_SUFFIX = "_dead"


def with_dead_units(model: AgentModel) -> AgentModel:
    """``model`` for an ensemble with an unknown number of broken units: every state gets a
    dead twin (``R`` → ``R_dead``) that moves under the same broadcast in the same way but
    gives no output. A filter on this model estimates the dead count online (its counts
    are [working; dead], and their sum is N_total)."""
    def twin(state: str) -> str:
        return state + DEAD_SUFFIX
    return AgentModel(
        state_names=model.state_names + tuple(map(twin, model.state_names)),
        controlled=model.controlled + tuple((k, twin(a), twin(b)) for k, a, b in model.controlled),
        forced=model.forced + tuple((twin(a), twin(b)) for a, b in model.forced),
        force_row=tuple(model.force_row) + (0.0,) * model.n_states,
        heater_states=model.heater_states + tuple(map(twin, model.heater_states)),
        name=model.name + DEAD_SUFFIX,
    )


@functools.lru_cache(maxsize=64)
def dead_mask(model: AgentModel) -> np.ndarray:
    """Boolean (m,), read-only: True for the dead twins of :func:`with_dead_units` (all False
    otherwise). Cached: the Monte Carlo asks every step."""
    names, half = model.state_names, model.n_states // 2
    twins = model.n_states % 2 == 0 and names[half:] == tuple(s + DEAD_SUFFIX for s in names[:half])
    mask = (np.arange(model.n_states) >= half) & twins
    mask.setflags(write=False)
    return mask


def validate_transition_matrix(A: np.ndarray, n_states: int) -> np.ndarray:
    """Check that ``A`` (..., m, m) is a valid broadcast matrix and return it.

    Square, matching the model's m, finite, entries in [0, 1], columns summing to 1
    within 1e-9 (A_ij = P(next = i | now = j), eq 3).
    """
    A = np.asarray(A, dtype=float)
    if A.ndim < 2 or A.shape[-1] != A.shape[-2]:
        raise ValueError(f"a broadcast matrix must be square, got shape {A.shape}")
    if A.shape[-1] != n_states:
        raise ValueError(f"broadcast matrix is {A.shape[-1]}x{A.shape[-1]} but the agent "
                         f"model has {n_states} states")
    if not np.all(np.isfinite(A)):
        raise ValueError("broadcast matrix has non-finite entries")
    if np.any(A < 0) or np.any(A > 1):
        raise ValueError("broadcast matrix entries must lie in [0, 1]")
    column_error = np.max(np.abs(A.sum(axis=-2) - 1.0))
    if column_error > COLUMN_SUM_TOLERANCE:
        raise ValueError(f"broadcast matrix columns must sum to 1 (A_ij = P(i | j)); "
                         f"worst column is off by {column_error:.3g}")
    return A


def two_state(force_row=(0.0, 1.0)) -> AgentModel:
    """The two-state actuator (R, C) of eq 22-23, broadcast u = (p_RC, p_CR)."""
    return AgentModel(
        state_names=("R", "C"),
        controlled=(("p_RC", "R", "C"), ("p_CR", "C", "R")),
        forced=(),
        force_row=tuple(force_row),
        heater_states=("C",),
        name="two-state",
    )


PAPER_FORCE_ROW = (0.0, 0.65, 0.9, 1.0, 0.35, 0.1)


def refractory(delay_heating: int = 2, delay_cooling: int = 2,
               force_row=PAPER_FORCE_ROW) -> AgentModel:
    """The refractory augmented model of Fig. 4 (eq 24-25).

    States R, C1..C_dh, C, R1..R_dc; R -> C1 with p_RC, C1 -> ... -> C forced,
    C -> R1 with p_CR, R1 -> ... -> R forced. ``delay_heating = delay_cooling = 2``
    with the default force row is the paper's six-state model. The heater is on in
    the contracting states C1..C.
    """
    if delay_heating < 0 or delay_cooling < 0:
        raise ValueError("delay state counts must be >= 0")
    heat = tuple(f"C{i}" for i in range(1, delay_heating + 1))
    cool = tuple(f"R{i}" for i in range(1, delay_cooling + 1))
    on_path, off_path = heat + ("C",), cool + ("R",)
    forced = tuple(zip(on_path[:-1], on_path[1:])) + tuple(zip(off_path[:-1], off_path[1:]))
    return AgentModel(
        state_names=("R",) + heat + ("C",) + cool,
        controlled=(("p_RC", "R", on_path[0]), ("p_CR", "C", off_path[0])),
        forced=forced,
        force_row=tuple(force_row),
        heater_states=on_path,
        name=f"refractory-{delay_heating}-{delay_cooling}",
    )
