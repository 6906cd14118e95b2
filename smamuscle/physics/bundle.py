"""The frozen geometry of the wire bundles in their scene: compiled once, read by every step.

A :class:`BundleGeometry` is what the physics plant derives from its configuration and
never changes: the compiled MuJoCo model, its bundles and their resolved indices, how the
wires are grouped into fascicle tendons, the wire as installed (a loaded scene's bias
stretches and orients the cold wire) and the scene's fastest mode, which bounds the
physics step.
It also maps between wires and tendons (a fascicle's wires share its length; its tendon
pulls with their summed tension) and installs the wires of a block of runs.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import mujoco
import numpy as np

from . import joint, mjcf, sma
from .wire import WireParams


@dataclass(frozen=True, eq=False)
class BundleGeometry:
    """The plant's wires in ``model``: one or more bundles (:attr:`names`) of
    ``units_per_bundle`` wires each, side by side in the wire arrays (bundle b's wires are
    columns :meth:`columns` (b)), on ``n_tendons`` tendons (see the module docstring).

    Build it with :meth:`build`; its arrays are read-only.
    """

    model: mujoco.MjModel
    names: tuple[str, ...]          # the bundles, in the order of their wires and tendons
    indices: tuple[mjcf.BundleIndex, ...]
    units_per_bundle: int
    fascicle_of: np.ndarray         # (n_units,) the tendon of each wire, over all bundles
    fascicle_starts: np.ndarray     # (n_tendons,) the first wire of each tendon
    tendon_ids: np.ndarray          # (n_tendons,) every bundle's tendons, in order
    actuator_ids: np.ndarray        # (n_tendons,) and their actuators
    rest_length_m: np.ndarray       # (n_tendons,) at the reference configuration
    wire: WireParams                # as installed (pre-strain under the scene's bias)
    bias_tension_N: float           # per-wire tension of the load at rest at the reference (0: isometric)
    fastest_mode_rad_s: float       # with austenite (stiffest) wires; 0 without a degree of freedom

    @classmethod
    def build(cls, scene: str | UserScene, wire: WireParams, n_units: int, *, physics_step_s: float,
              fascicles: int = 0, joint_spring_N_m_per_rad: float = 0.0,
              joint_pre_strain: float = joint.INSTALLED_STRAIN) -> BundleGeometry:
        """The bundles of ``n_units`` wires each in ``scene``: a bench rig (one, ``muscle``),
        the joint (the flexor and the extensor) or a :class:`UserScene`. The bench rigs, whose
        wires lie side by side, get one tendon per wire up to
        :data:`~smamuscle.physics.mjcf.FASCICLES_AUTO` wires, else that many fascicles; the
        joint, whose wires share one path (the same sites and pulley), one tendon a bundle,
        which carries them exactly. ``fascicles``, if set, overrides both: contiguous groups
        of wires whose sizes differ by at most one. A user's bundles have the tendons they
        were attached with. ``joint_spring_N_m_per_rad`` is the joint's return spring and
        ``joint_pre_strain`` the strain its wires are installed at, at 0° (a user's model
        carries its own springs; :func:`~smamuscle.physics.rigs.user_joint` sets its wires')."""
        if isinstance(fascicles, bool) or int(fascicles) != fascicles or not 0 <= fascicles <= n_units:
            raise ValueError(f"fascicles must be an integer from 0 (automatic) to n_units={n_units}, "
                             f"got {fascicles!r}")
        joint_only = [name for name, value, default in (("joint_spring_N_m_per_rad", joint_spring_N_m_per_rad, 0.0),
                                                        ("joint_pre_strain", joint_pre_strain, joint.INSTALLED_STRAIN))
                      if value != default]
        if joint_only and scene != joint.SCENE:
            raise ValueError(f"{' and '.join(joint_only)} {'is' if len(joint_only) == 1 else 'are'} the built-in "
                             f"joint's; {scene} has none (a model of your own carries its springs and sets its wires' "
                             "pre-strain in physics.rigs.user_joint; a bench rig's pre-strain is its wire file's "
                             "pre_strain_percent)")
        length, tendons_wanted = float(np.mean(wire.length_m)), int(fascicles) or min(n_units, mjcf.FASCICLES_AUTO)
        names: tuple[str, ...]
        if isinstance(scene, UserScene):
            model, names = scene.compiled(physics_step_s), scene.bundles
        elif scene == joint.SCENE:      # antagonists, installed stretched at angle 0
            model, _ = joint.build_joint_model(n_units, length, fascicles=int(fascicles) or 1, wire=wire,
                                               timestep_s=physics_step_s,
                                               spring_N_m_per_rad=joint_spring_N_m_per_rad)
            names, wire = joint.BUNDLES, wire.replace(pre_strain=joint_pre_strain)
        else:
            model = mjcf.build_model(scene, tendons_wanted, length, timestep_s=physics_step_s, n_wires=n_units,
                                     wire=wire)
            names = (mjcf.BENCH_BUNDLE,)
        indices = tuple(mjcf.BundleIndex.from_model(model, name) for name in names)
        n_tendons = _tendons_per_bundle(indices, names, n_units, fascicles)
        one = (np.arange(n_units) * n_tendons) // n_units
        fascicle_of = np.concatenate([one + b * n_tendons for b in range(len(names))])
        wires_per_tendon = np.bincount(fascicle_of)
        tendons = _read_only(np.concatenate([ix.tendon_ids for ix in indices]))
        bias = mjcf.bias_tension_N(model, wires_per_tendon, tendons)
        if bias:       # the bias has stretched the cold wire: its pre-strain is the cold strain under it
            stress = bias / float(np.mean(wire.area_m2))
            wire = wire.replace(pre_strain=float(sma.cold_strain_for_stress(wire, stress)))
        stiffness = wire.modulus_austenite_Pa * np.mean(wire.area_m2) / np.mean(wire.length_m)
        return cls(model, names, indices, n_units, _read_only(fascicle_of),
                   _read_only(np.searchsorted(fascicle_of, np.arange(wires_per_tendon.size))), tendons,
                   _read_only(np.concatenate([ix.actuator_ids for ix in indices])),
                   _read_only(np.concatenate([ix.rest_length_m for ix in indices])), wire, bias,
                   mjcf.fastest_mode_rad_s(model, stiffness * wires_per_tendon, tendons))

    @property
    def index(self) -> mjcf.BundleIndex:
        """The first bundle's indices (the bench rigs' only one)."""
        return self.indices[0]

    @property
    def n_units(self) -> int:
        """Every bundle's wires."""
        return self.fascicle_of.size

    @property
    def n_tendons(self) -> int:
        return self.fascicle_starts.size

    def columns(self, bundle: int) -> slice:
        """The wire columns of bundle ``bundle``."""
        return slice(bundle * self.units_per_bundle, (bundle + 1) * self.units_per_bundle)

    def site_ids(self, end: str) -> np.ndarray:
        """``(n_tendons,)`` every tendon's ``"origin"`` or ``"insertion"`` site."""
        return np.concatenate([getattr(ix, f"{end}_site_ids") for ix in self.indices])

    @property
    def stable_step_s(self) -> float:
        """The largest stable physics step, 2/ω (inf for a scene without a degree of freedom)."""
        omega = self.fastest_mode_rad_s
        return 2.0 / omega if omega > 0 else np.inf

    @property
    def moves(self) -> bool:
        """Whether the load has a degree of freedom (else the wires keep their lengths)."""
        return self.model.nv > 0

    def strain(self, tendon_lengths: np.ndarray, params: WireParams, inverse_length=None) -> np.ndarray:
        """``(n_runs, n_units)`` wire strain from the tendon lengths: pre_strain + (L − ℓ_i)/ℓ_i,
        ℓ_i each unit's wire length (a fascicle's wires share its tendon's L); ``inverse_length``
        is 1/ℓ_i if already at hand (the plant computes it once per control period)."""
        if inverse_length is None:
            inverse_length = np.reciprocal(params.length_m)
        strain = np.multiply(self.wire_lengths(tendon_lengths), inverse_length)
        strain += params.pre_strain - 1.0
        return strain

    def wire_lengths(self, tendon_lengths: np.ndarray) -> np.ndarray:
        """``(n_runs, n_units)`` wire lengths from the tendons' ``(n_runs, n_tendons)``."""
        return tendon_lengths if self.n_tendons == self.n_units else tendon_lengths[:, self.fascicle_of]

    def tendon_tension(self, tension: np.ndarray) -> np.ndarray:
        """``(n_runs, n_tendons)``: each fascicle pulls with the sum of its wires' tensions."""
        if self.n_tendons == self.n_units:
            return tension
        return np.add.reduceat(tension, self.fascicle_starts, axis=1)

    def installed(self, params: WireParams) -> tuple[sma.SMAState, np.ndarray]:
        """The state and tension of wires ``params`` (per-unit rows ``(n_runs, n_units)``)
        relaxed at ambient at the reference, as installed. A loaded wire is oriented by its
        bias; a wire held at fixed length was trained there (one heating and cooling cycle,
        as actuators are before use)."""
        rest = self.rest_length_m[self.fascicle_of]
        strain = params.pre_strain + (rest - params.length_m) / params.length_m
        detwinned = sma.installed_detwinned_fraction if self.bias_tension_N else sma.trained_detwinned_fraction
        state = sma.initial_state(params, (np.shape(params.length_m)[0], self.n_units), detwinned(params, strain))
        return state, sma.tension_N(params, strain, state.temperature_K, state.martensite_fraction,
                                    state.detwinned_fraction)


@dataclass(frozen=True)
class UserScene:
    """A MuJoCo model of the user's with SMA bundles attached (:func:`~smamuscle.physics.mjcf.attach_bundle`):
    a private copy of its spec, the bundles' names in the order of the plant's wires and
    broadcast, and the SHA-256 of its MJCF text, which is its identity (two scenes are equal
    when their models are). The physics plant steps it like a built-in scene
    (``Rig(scene=UserScene.of(spec, flexor, extensor), physics_step_s=...)``, a step of its
    own: the default is the isometric scene's), with the rig's wire in every bundle.
    """

    spec: mujoco.MjSpec = field(repr=False, compare=False)
    bundles: tuple[str, ...]
    digest: str = field(repr=False)
    name: str = "user model"

    @classmethod
    def of(cls, spec: mujoco.MjSpec, *bundles: mjcf.AttachedBundle, name: str = "user model") -> UserScene:
        """The scene of ``spec`` with ``bundles`` attached (each the handle attach_bundle returned);
        later changes to ``spec`` do not reach it."""
        if not bundles:
            raise ValueError("a user scene needs at least one bundle: attach one with attach_bundle")
        mine = spec.copy()
        return cls(mine, tuple(b.name for b in bundles), hashlib.sha256(mine.to_xml().encode()).hexdigest(), name)

    def compiled(self, physics_step_s: float) -> mujoco.MjModel:
        spec = self.spec.copy()
        spec.option.timestep = physics_step_s
        return spec.compile()

    def __str__(self) -> str:
        return f"{self.name} (bundles {', '.join(self.bundles)})"

    def __repr__(self) -> str:                   # what errors name: the model, not its fields
        return f"'{self}'"


def _tendons_per_bundle(indices, names, n_units: int, fascicles: int) -> int:
    """The tendons of each bundle, the same for all, and no more than its ``n_units`` wires."""
    counts = {ix.n_units for ix in indices}
    if len(counts) != 1:
        raise ValueError(f"the bundles {names} have different numbers of tendons "
                         f"({[ix.n_units for ix in indices]}); attach them with the same n_units and fascicles")
    n_tendons = counts.pop()
    if n_tendons > n_units or (fascicles and fascicles != n_tendons):
        raise ValueError(f"each bundle has {n_tendons} tendons: n_units={n_units} wires must be at least that "
                         f"many (and fascicles 0 or {n_tendons})")
    return n_tendons


def _read_only(values: np.ndarray) -> np.ndarray:
    values.setflags(write=False)
    return values
