"""The SMA muscle in MuJoCo: bundles of wires attached to any MJCF model, and the test rigs.

:func:`attach_bundle` adds one named bundle of ``n_units`` parallel wires to a
``mujoco.MjSpec``, between an origin site and an insertion site (through optional via
sites or wrapping geoms): per tendon (a wire, or a fascicle of wires) a spatial tendon,
a tension actuator, a length and a force sensor, and at the origin a massless mount body
carrying the bundle's load cell. Its :class:`AttachedBundle` handle resolves the indices
of the compiled model once (:class:`BundleIndex`).

The three bench rigs, ``models/scene_<scene>.xml``, hold an anchor ``plate`` (with site
``muscle_origin`` on its lower face) and a ``hook`` (site ``muscle_insertion``);
:func:`build_spec` sizes them for the bundle, scales the scene's per-unit rig values
(mass, inertia, damping, stiffness by the number of wires; lengths by ``wire_length_m``,
for scene files written for one wire of ``REFERENCE_WIRE_LENGTH_M``) and attaches the
bundle ``muscle`` on a square grid. Conventions, units and sources: ``models/README.md``.

The plant writes wire tensions to ``ctrl`` (newtons, >= 0, positive pulls origin and
insertion together) and reads wire lengths from ``ten_length``. Compute each step's
tension from the CURRENT lengths (``mj_step1`` / ctrl / ``mj_step2``, or
``mujoco.batch.Batch.step(stage=mjSTAGE_VEL)``): the lengths ``mj_step`` leaves behind
are one step old, and that lag destabilises the load on stiff wires (models/README.md,
"Time step and the plant's coupling").
"""
from __future__ import annotations

import importlib.resources
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .wire import WireParams, load_wire

SCENES = ("isometric", "isotonic", "spring")
#: the bench rigs' bundle, and the sites it runs between
BENCH_BUNDLE, ORIGIN_SITE, INSERTION_SITE = "muscle", "muscle_origin", "muscle_insertion"
PLATE_BODY, HOOK_BODY = "plate", "hook"
PLATE_GEOM, HOOK_GEOM, POSITION_SENSOR = "plate_geom", "hook_geom", "load_position"
#: above this many wires, a bundle has this many tendons, each a fascicle of parallel wires
#: (every wire keeps its own thermal and phase state; a fascicle's share its length)
FASCICLES_AUTO = 100
#: The wire length the scene files are written for (their per-unit rig values).
REFERENCE_WIRE_LENGTH_M = 0.1
#: Component of a load cell's force along the wires (its site's z axis, away from the
#: bundle); positive when the wires pull.
LOAD_CELL_AXIS = 2
#: how wires are drawn: the render radius is this many times the real one (visible in the
#: viewer; no physical effect on a tendon), and their colour
RENDER_WIDTH_FACTOR, WIRE_RGBA, SITE_SIZE_M = 5.0, (0.78, 0.78, 0.84, 1.0), 0.0003


def models_dir():
    """The directory holding the MJCF files.

    The package ``smamuscle.models`` when installed (pyproject maps the repository's
    ``models/`` there), else the repository-level ``models/`` next to the package.
    """
    packaged = importlib.resources.files("smamuscle") / "models"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[2] / "models"


def unit_prefix(unit: int, n_units: int) -> str:
    """Name prefix of tendon ``unit``: ``unit_007_`` (at least 3 digits, more if needed)."""
    return f"unit_{unit:0{max(3, len(str(n_units - 1)))}d}_"


@dataclass(frozen=True)
class AttachedBundle:
    """The handle of a bundle added by :func:`attach_bundle`: ``n_units`` wires of ``wire``
    on ``n_tendons`` tendons, their elements named ``<name>/unit_007_wire`` and so on."""

    name: str
    n_units: int
    n_tendons: int
    wire: WireParams

    def element(self, tendon: int, part: str) -> str:
        """The name of tendon ``tendon``'s ``part`` (origin, insertion, wire, act, len, frc)."""
        return f"{self.name}/{unit_prefix(tendon, self.n_tendons)}{part}"

    @property
    def load_cell(self) -> str:
        """The bundle's force sensor at its origin (component 2: the pull, N)."""
        return f"{self.name}/load_cell"

    @property
    def fascicle_of(self) -> np.ndarray:
        """``(n_units,)`` the tendon of each wire: contiguous groups whose sizes differ by ≤ 1."""
        return (np.arange(self.n_units) * self.n_tendons) // self.n_units

    def index(self, model: mujoco.MjModel) -> BundleIndex:
        """The bundle's indices in ``model`` (compiled from the spec it was attached to)."""
        return BundleIndex.from_model(model, self.name)


def attach_bundle(spec: mujoco.MjSpec, name: str, *, origin: str, insertion: str, n_units: int,
                  via: Sequence[str | tuple[str, str]] = (), wire: WireParams | str | None = None,
                  fascicles: int | None = None,
                  wire_pitch_m: float = 0.0) -> AttachedBundle:
    """Add the bundle ``name`` of ``n_units`` parallel SMA wires to ``spec``; return its handle.

    Parameters
    ----------
    spec : the model to attach to (changed in place; compile it after the last bundle).
    name : the bundle's name, the prefix of every element it adds (``<name>/...``).
    origin, insertion : sites the wires run between. The origin's end is fixed in the
        muscle's frame (its load cell is there); the insertion's pulls the load.
    via : sites the wires pass through, or geoms (spheres, cylinders) they wrap around
        (a pulley), in order from the origin; ``(geom, side_site)`` makes a wire wrap
        on the side of the geom where ``side_site`` is (MuJoCo's sidesite), where the
        shortest way round would take the other side.
    wire : the wire: a :class:`~smamuscle.physics.wire.WireParams`, a wire file or
        ``"flexinol"``; default Flexinol 0.100 mm LT. It sets the render width here; the
        handle carries it to the plant.
    fascicles : MuJoCo tendons the wires are grouped into (each wire keeps its own
        thermal and phase state, a fascicle's share its length); default one per wire up
        to :data:`FASCICLES_AUTO` wires, then that many.
    wire_pitch_m : lay straight bundles (no ``via``) out on a square grid of this pitch
        across the line between the ends, each tendon between its own pair of sites
        (geometric only: the wires stay parallel); 0 puts every tendon on the two sites.
    """
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][\w.-]*", name):
        raise ValueError(f"bundle name must be a word (letters, digits, _ . -), got {name!r}")
    if isinstance(n_units, bool) or not isinstance(n_units, (int, np.integer)) or n_units < 1:
        raise ValueError(f"n_units must be an integer >= 1, got {n_units!r}")
    n_units = int(n_units)
    if fascicles is not None and (isinstance(fascicles, bool) or int(fascicles) != fascicles
                                  or not 1 <= fascicles <= n_units):
        raise ValueError(f"fascicles must be an integer from 1 to n_units={n_units} (or None: automatic), "
                         f"got {fascicles!r}")
    if not (math.isfinite(wire_pitch_m) and wire_pitch_m >= 0):
        raise ValueError(f"wire_pitch_m must be a finite number >= 0, got {wire_pitch_m!r}")
    if wire_pitch_m and via:
        raise ValueError("wire_pitch_m lays out straight bundles only; a bundle with via points runs on its sites")
    wire = WireParams() if wire is None else load_wire(wire) if isinstance(wire, str) else wire
    handle = AttachedBundle(name, n_units, int(fascicles or min(n_units, FASCICLES_AUTO)), wire)
    if any(s.name.startswith(name + "/") for s in spec.sites):
        raise ValueError(f"the model already has a bundle named {name!r}; give each bundle its own name")
    _add_bundle(spec.copy(), handle, origin, insertion, via, wire_pitch_m)    # a bad bundle changes nothing
    _add_bundle(spec, handle, origin, insertion, via, wire_pitch_m)
    return handle


def _add_bundle(spec: mujoco.MjSpec, handle: AttachedBundle, origin: str, insertion: str,
                via: Sequence[str | tuple[str, str]], wire_pitch_m: float) -> None:
    """Add the elements of ``handle``'s bundle to ``spec`` (see :func:`attach_bundle`)."""
    model = _compiled(spec)
    ends = [_site_id(model, origin, "origin"), _site_id(model, insertion, "insertion")]
    path = [_via(model, v) for v in via]
    offsets = np.zeros((handle.n_tendons, 3))
    if wire_pitch_m:
        grid = grid_offsets(handle.n_tendons, wire_pitch_m)
        across = _across(model, ends)
        offsets = grid[:, :1] * across[0] + grid[:, 1:2] * across[1]
    posed = _posed(model)
    mount = spec.site(origin).parent.add_body(name=f"{handle.name}/mount", pos=model.site_pos[ends[0]].copy(),
                                              quat=model.site_quat[ends[0]].copy())
    mount_sites = _add_sites(mount, handle, "origin", np.zeros(3), posed.site_xmat[ends[0]], offsets)
    insertion_sites = _add_sites(spec.site(insertion).parent, handle, "insertion", model.site_pos[ends[1]],
                                 posed.xmat[int(model.site_bodyid[ends[1]])], offsets)
    radius = float(np.mean(handle.wire.diameter_m)) / 2
    for k in range(handle.n_tendons):
        tendon = spec.add_tendon(name=handle.element(k, "wire"), width=RENDER_WIDTH_FACTOR * radius,
                                 rgba=list(WIRE_RGBA))
        tendon.wrap_site(mount_sites[k])
        for kind, target, side in path:
            if kind == "site":
                tendon.wrap_site(target)
            else:
                tendon.wrap_geom(target, side)
        tendon.wrap_site(insertion_sites[k])
        actuator = spec.add_actuator(name=handle.element(k, "act"), target=handle.element(k, "wire"),
                                     trntype=mujoco.mjtTrn.mjTRN_TENDON)
        actuator.set_to_motor()
        actuator.gear[0] = -1.0                 # ctrl > 0 shortens the tendon: the wire's pull
        actuator.ctrllimited = False
    for part, kind, target in (("len", mujoco.mjtSensor.mjSENS_TENDONPOS, mujoco.mjtObj.mjOBJ_TENDON),
                               ("frc", mujoco.mjtSensor.mjSENS_ACTUATORFRC, mujoco.mjtObj.mjOBJ_ACTUATOR)):
        for k in range(handle.n_tendons):
            spec.add_sensor(name=handle.element(k, part), type=kind, objtype=target,
                            objname=handle.element(k, "wire" if part == "len" else "act"))
    cell = mount.add_site(name=handle.load_cell, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.001, 0.001, 0.001],
                          rgba=[0.9, 0.3, 0.2, 1.0], group=3)
    spec.add_sensor(name=handle.load_cell, type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname=handle.load_cell)
    cell.quat = _away_from_the_wires(_compiled(spec), handle)


def _compiled(spec: mujoco.MjSpec) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as failure:
        raise ValueError(f"the model does not compile with the bundle attached: {failure}") from None


#: where each of a bundle's sites belongs, for the error that names a missing one
_SITE_ROLES = {"origin": "the body the wires start from", "insertion": "the body the wires pull",
               "side site": "the side of the wrapping geom the wires must pass"}


def _site_id(model: mujoco.MjModel, name: str, role: str) -> int:
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    if site < 0:
        raise ValueError(f"the bundle's {role} {name!r} is not a site of the model; add <site name={name!r}/> "
                         f"to {_SITE_ROLES[role]}")
    return site


def _via(model: mujoco.MjModel, point: str | tuple[str, str]) -> tuple[str, str, str]:
    """``("site", name, "")`` or ``("geom", name, side site)`` of a via point (a wrapping
    geom must be a sphere or a cylinder)."""
    name, side = (point, "") if isinstance(point, str) else point
    if not side and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) >= 0:
        return "site", name, ""
    geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    if geom < 0 or int(model.geom_type[geom]) not in (int(mujoco.mjtGeom.mjGEOM_SPHERE),
                                                      int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
        raise ValueError(f"via point {name!r} is neither a site nor a sphere or cylinder geom of the model")
    if side:
        _site_id(model, side, "side site")
    return "geom", name, side


def _posed(model: mujoco.MjModel) -> mujoco.MjData:
    """The model's data at its reference configuration, positions and tendon paths computed."""
    data = mujoco.MjData(model)
    mujoco.mj_fwdPosition(model, data)
    return data


def _across(model: mujoco.MjModel, ends: list[int]) -> np.ndarray:
    """Two world unit vectors across a straight bundle: the rows x and columns y of its
    grid (for a bundle along z, the world's x and y)."""
    data = _posed(model)
    line = data.site_xpos[ends[0]] - data.site_xpos[ends[1]]
    if not np.linalg.norm(line) > 0:
        raise ValueError("the origin and the insertion coincide; the wires need a length")
    z = line / np.linalg.norm(line)
    x = np.eye(3)[int(np.argmin(np.abs(z)))]          # the world axis most across the bundle
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x)])


def _add_sites(body, handle: AttachedBundle, part: str, at: np.ndarray, frame: np.ndarray,
               world_offsets: np.ndarray) -> list[str]:
    """Each tendon's ``part`` site on ``body``: at ``at`` (in the body's frame, whose world
    orientation is ``frame``, 3x3 flattened) plus its offset across the bundle; their names."""
    rotation = np.reshape(frame, (3, 3))
    names = [handle.element(k, part) for k in range(handle.n_tendons)]
    for name, offset in zip(names, world_offsets):
        body.add_site(name=name, pos=at + rotation.T @ offset, size=[SITE_SIZE_M, 0, 0], group=3)
    return names


def _away_from_the_wires(model: mujoco.MjModel, handle: AttachedBundle) -> np.ndarray:
    """The load cell's orientation in its mount: z along the first segment of tendon 0,
    pointing away from the wires (so its component 2 is the pull)."""
    data = _posed(model)
    tendon = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, handle.element(0, "wire"))
    first = int(data.ten_wrapadr[tendon])
    points = data.wrap_xpos.reshape(-1, 3)           # the path points of every tendon, in order
    start, next_point = points[first], points[first + 1]
    if not np.linalg.norm(start - next_point) > 0:
        raise ValueError(f"bundle {handle.name!r} starts on its next point; the wires need a length")
    mount = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{handle.name}/mount")
    away = data.xmat[mount].reshape(3, 3).T @ (start - next_point)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, away / np.linalg.norm(away))
    return quat


def build_spec(scene: str = "isometric", n_units: int = 50, wire_length_m: float = 0.1, *,
               wire_pitch_m: float = 0.002, timestep_s: float | None = None,
               load_mass_kg: float | None = None, n_wires: int | None = None,
               wire: WireParams | None = None) -> mujoco.MjSpec:
    """The MjSpec of an ``n_units``-tendon muscle in rig ``scene``.

    Parameters
    ----------
    scene : {"isometric", "isotonic", "spring"}
        ``isometric``: hook welded to the world through the load cell.
        ``isotonic``: hook carries a hanging mass on a damped vertical slide.
        ``spring``: hook rides a slide against a pre-loaded bias spring.
    n_units : int
        Number of tendons, >= 1: one per wire, or each a fascicle of the ``n_wires``.
    wire_length_m : float
        Wire length at the reference configuration (slide coordinate 0).
    wire_pitch_m : float
        Spacing of the square tendon grid (visual and geometric only: the wires are
        parallel, so it does not change the mechanics).
    timestep_s : float, optional
        Physics step; default the scene file's (1 ms, see models/README.md).
    load_mass_kg : float, optional
        Moving mass of the isotonic/spring load; default 60 g per wire.
    n_wires : int, optional
        Wires the rig is sized for (its load scales with them); default ``n_units``.
    wire : WireParams, optional
        The wire (its diameter sets the render width); default Flexinol 0.100 mm LT.

    Returns
    -------
    mujoco.MjSpec
        Uncompiled; :func:`build_model` compiles it and checks the wire lengths.
    """
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; valid scenes: {', '.join(SCENES)}")
    if isinstance(n_units, bool) or not isinstance(n_units, (int, np.integer)) or n_units < 1:
        raise ValueError(f"n_units must be an integer >= 1, got {n_units!r}")
    n_units = int(n_units)
    n_wires = n_units if n_wires is None else int(n_wires)
    if n_wires < n_units:
        raise ValueError(f"n_wires={n_wires} must be at least the n_units={n_units} tendons it is grouped into")
    for name, value in (("wire_length_m", wire_length_m), ("wire_pitch_m", wire_pitch_m),
                        ("timestep_s", timestep_s), ("load_mass_kg", load_mass_kg)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")

    spec = mujoco.MjSpec.from_string((models_dir() / f"scene_{scene}.xml").read_text())
    if timestep_s is not None:
        spec.option.timestep = timestep_s
    _size_plates(spec, n_wires, wire_pitch_m)
    spec.body(PLATE_BODY).pos[2] = wire_length_m
    _scale_load(spec, n_wires, wire_length_m / REFERENCE_WIRE_LENGTH_M, load_mass_kg)
    attach_bundle(spec, BENCH_BUNDLE, origin=ORIGIN_SITE, insertion=INSERTION_SITE, n_units=n_wires,
                  wire=wire, fascicles=n_units, wire_pitch_m=wire_pitch_m)
    return spec


def build_model(scene: str = "isometric", n_units: int = 50, wire_length_m: float = 0.1, *,
                wire_pitch_m: float = 0.002, timestep_s: float | None = None,
                load_mass_kg: float | None = None, n_wires: int | None = None,
                wire: WireParams | None = None) -> mujoco.MjModel:
    """Compile :func:`build_spec` (same arguments) and check every wire's rest length."""
    model = build_spec(scene, n_units, wire_length_m, wire_pitch_m=wire_pitch_m, timestep_s=timestep_s,
                       load_mass_kg=load_mass_kg, n_wires=n_wires, wire=wire).compile()
    index = BundleIndex.from_model(model)
    if not np.allclose(index.rest_length_m, wire_length_m, rtol=1e-9, atol=0.0):
        raise ValueError(f"scene {scene!r} is malformed: wire rest lengths "
                         f"{index.rest_length_m.min()}..{index.rest_length_m.max()} m != "
                         f"{wire_length_m} m; the frame holding the plate must have its origin "
                         "at the hook's reference position")
    return model


# --- numbers (MjSpec) ----------------------------------------------------------------

def grid_offsets(n_units: int, wire_pitch_m: float) -> np.ndarray:
    """(n_units, 3) offsets of the wires on a centred, row-major square grid."""
    n_cols = math.ceil(math.sqrt(n_units))
    n_rows = math.ceil(n_units / n_cols)
    unit = np.arange(n_units)
    col, row = unit % n_cols, unit // n_cols
    return np.stack([(col - (n_cols - 1) / 2) * wire_pitch_m,
                     (row - (n_rows - 1) / 2) * wire_pitch_m,
                     np.zeros(n_units)], axis=1)


def _size_plates(spec: mujoco.MjSpec, n_wires: int, wire_pitch_m: float) -> None:
    """Plates sized for the grid of all ``n_wires`` (their mass with them): 1.5 pitches of margin."""
    half = np.abs(grid_offsets(n_wires, wire_pitch_m)[:, :2]).max(axis=0) + 1.5 * wire_pitch_m
    for body in (spec.body(PLATE_BODY), spec.body(HOOK_BODY)):
        for geom in body.geoms:
            if geom.type == mujoco.mjtGeom.mjGEOM_BOX:
                geom.size[:2] = half


def _scale_load(spec: mujoco.MjSpec, n_units: int, length_ratio: float,
                load_mass_kg: float | None) -> None:
    """Per-unit rig values -> values for n_units wires of length_ratio x the reference.

    Forces scale with n_units, so masses, inertias, damping and spring stiffness do;
    slide ranges and spring references scale with the wire length and stiffness
    inversely, which keeps the same strains and forces at the same relative stroke.
    """
    load = spec.body(HOOK_BODY).parent
    if load.name == spec.worldbody.name:
        if load_mass_kg is not None:
            raise ValueError("load_mass_kg applies to the isotonic and spring scenes only; "
                             "the isometric hook is welded to the world")
        return
    if not load.explicitinertial:
        raise ValueError(f"body {load.name!r} carrying the hook must declare <inertial>")
    factor = n_units if load_mass_kg is None else load_mass_kg / load.mass
    load.mass = load.mass * factor
    load.inertia = load.inertia * factor
    for joint in load.joints:
        joint.damping = joint.damping * n_units
        joint.frictionloss = joint.frictionloss * n_units
        joint.stiffness = joint.stiffness * (n_units / length_ratio)
        joint.springref = joint.springref * length_ratio
        joint.range = joint.range * length_ratio


# --- mechanics of a compiled scene -----------------------------------------------------

def wire_jacobian(model: mujoco.MjModel, tendon_ids=None) -> np.ndarray:
    """(n_tendons, nv): d(tendon length)/dq at the reference configuration (central
    differences), of ``tendon_ids`` (default: the bench bundle's)."""
    tendons = BundleIndex.from_model(model).tendon_ids if tendon_ids is None else np.asarray(tendon_ids)
    data = mujoco.MjData(model)
    jacobian = np.empty((tendons.size, model.nv))
    h = 1e-7 * REFERENCE_WIRE_LENGTH_M
    for dof in range(model.nv):
        lengths = []
        for sign in (1.0, -1.0):
            mujoco.mj_resetData(model, data)
            velocity = np.zeros(model.nv)
            velocity[dof] = sign * h
            mujoco.mj_integratePos(model, data.qpos, velocity, 1.0)
            mujoco.mj_fwdPosition(model, data)
            lengths.append(data.ten_length[tendons].copy())
        jacobian[:, dof] = (lengths[0] - lengths[1]) / (2 * h)
    return jacobian


def bias_tension_N(model: mujoco.MjModel, wires_per_tendon=1, tendon_ids=None) -> float:
    """The tension each wire carries when the bundle holds the load at the reference,
    at rest (the hanging weight, the bias spring's preload); 0 in the isometric rig, and
    0 where equal tensions in every wire pull no way at all (antagonists: the joint).
    ``wires_per_tendon`` (one value per tendon, or one for all): the wires of each
    fascicle, which share its tendon's length and add their tensions; ``tendon_ids`` the
    wires' tendons (default: the bench bundle's)."""
    if model.nv == 0:
        return 0.0
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    load = data.qfrc_bias - data.qfrc_passive            # what the wires must supply
    jacobian = wire_jacobian(model, tendon_ids)
    weights = np.broadcast_to(np.asarray(wires_per_tendon, dtype=float), jacobian.shape[:1])
    pulls = -(weights[:, None] * jacobian)
    per_tension = pulls.sum(axis=0)                      # a tension t in every wire pulls t·Σ n_f(−J_f)
    if np.linalg.norm(per_tension) <= 1e-6 * np.abs(pulls).sum():
        return 0.0
    return float(np.linalg.lstsq(per_tension[:, None], load, rcond=None)[0][0])


def fastest_mode_rad_s(model: mujoco.MjModel, wire_stiffness_N_m, tendon_ids=None) -> float:
    """Highest natural frequency of the load on its wires (and springs): √ max eig(M⁻¹ K),
    K = Σ k_i J_iᵀ J_i + joint stiffness, at the reference; 0 without a degree of freedom.

    The wire forces are computed from the lengths at the start of each step (explicit), so
    the semi-implicit Euler step of MuJoCo is stable only for Δt < 2/ω of this mode."""
    if model.nv == 0:
        return 0.0
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    jacobian = wire_jacobian(model, tendon_ids)
    stiffness = jacobian.T @ (np.broadcast_to(wire_stiffness_N_m, jacobian.shape[:1])[:, None] * jacobian)
    for joint in range(model.njnt):
        if int(model.jnt_type[joint]) in (int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)):
            dof = model.jnt_dofadr[joint]
            stiffness[dof, dof] += model.jnt_stiffness[joint]
    return float(np.sqrt(np.max(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real)))


# --- indices ---------------------------------------------------------------------------

def _frozen(values) -> np.ndarray:
    array = np.asarray(values, dtype=np.intp)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class BundleIndex:
    """Indices of one bundle in a compiled model, resolved once from its names.

    All per-tendon arrays are ``(n_units,)`` in tendon order, each a contiguous ascending
    range (so ``ids[0]:ids[-1] + 1`` is an equivalent slice).

    Attributes
    ----------
    n_units : the bundle's tendons (wires, or fascicles of wires).
    actuator_ids : ctrl / actuator_force columns of the tensions (N, >= 0 pulls).
    tendon_ids : ten_length / ten_velocity columns (m, m/s).
    length_sensor_adr, force_sensor_adr : sensordata indices of ``*_len`` and ``*_frc``.
    origin_site_ids, insertion_site_ids : each tendon's end sites.
    load_cell_adr : sensordata index of the pull at the origin (component
        ``LOAD_CELL_AXIS`` of ``<name>/load_cell``): the sum of the tensions, while the
        wires leave the origin in the direction they had when the bundle was attached
        (so in the shipped scenes; a first segment turned by Δ reads the pull · cos Δ).
    rest_length_m : tendon lengths at the reference configuration (model.tendon_length0).
    timestep_s : the physics step.
    The bench rigs' view: ``hook_body_id``, the body of the insertion, and
    ``load_body_id``, the body carrying it (0 = world in the isometric scene);
    ``load_joint_id``, ``load_qpos_adr``, ``load_dof_adr``, that body's first joint (the
    load's slide, + toward the plate; -1 if it has none); and, -1 in a model without
    them, ``position_sensor_adr`` of ``load_position`` (the slide, m) and
    ``plate_geom_id``, ``hook_geom_id``, the two plates' box geoms.
    """

    n_units: int
    actuator_ids: np.ndarray
    tendon_ids: np.ndarray
    length_sensor_adr: np.ndarray
    force_sensor_adr: np.ndarray
    origin_site_ids: np.ndarray
    insertion_site_ids: np.ndarray
    load_cell_adr: int
    hook_body_id: int
    load_body_id: int
    load_joint_id: int
    load_qpos_adr: int
    load_dof_adr: int
    position_sensor_adr: int
    plate_geom_id: int
    hook_geom_id: int
    rest_length_m: np.ndarray
    timestep_s: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel, name: str = BENCH_BUNDLE) -> BundleIndex:
        """Resolve the names of bundle ``name`` (attached by :func:`attach_bundle`)."""
        pattern = re.compile(rf"^{re.escape(name)}/unit_(\d+)_act$")
        units = sorted((int(match.group(1)), match.group(0)[:-3])
                       for i in range(model.nu)
                       if (match := pattern.match(model.actuator(i).name)))
        if not units or [k for k, _ in units] != list(range(len(units))):
            raise ValueError(f"model has no bundle {name!r} (actuators {name}/unit_000_act ... numbered 0..n-1); "
                             "attach one with smamuscle.physics.attach_bundle")

        def ids(kind: mujoco.mjtObj, suffix: str) -> list[int]:
            found = [mujoco.mj_name2id(model, kind, prefix + suffix) for _, prefix in units]
            if min(found) < 0:
                raise ValueError(f"bundle {name!r} lacks some element *_{suffix}")
            return found

        def named(kind: mujoco.mjtObj, element: str) -> int:
            return mujoco.mj_name2id(model, kind, element)

        tendons, sensor = ids(mujoco.mjtObj.mjOBJ_TENDON, "wire"), mujoco.mjtObj.mjOBJ_SENSOR
        load_cell = named(sensor, f"{name}/load_cell")
        if load_cell < 0:
            raise ValueError(f"bundle {name!r} lacks its load cell {name}/load_cell")
        insertion = ids(mujoco.mjtObj.mjOBJ_SITE, "insertion")
        hook = int(model.site_bodyid[insertion[0]])
        load = int(model.body_parentid[hook])
        joint = int(model.body_jntadr[load]) if load > 0 and model.body_jntnum[load] else -1
        position = named(sensor, POSITION_SENSOR)
        rest = np.array(model.tendon_length0[tendons])
        rest.setflags(write=False)
        return cls(
            n_units=len(units),
            actuator_ids=_frozen(ids(mujoco.mjtObj.mjOBJ_ACTUATOR, "act")),
            tendon_ids=_frozen(tendons),
            length_sensor_adr=_frozen(model.sensor_adr[ids(sensor, "len")]),
            force_sensor_adr=_frozen(model.sensor_adr[ids(sensor, "frc")]),
            origin_site_ids=_frozen(ids(mujoco.mjtObj.mjOBJ_SITE, "origin")),
            insertion_site_ids=_frozen(insertion),
            load_cell_adr=int(model.sensor_adr[load_cell]) + LOAD_CELL_AXIS,
            hook_body_id=hook,
            load_body_id=load,
            load_joint_id=joint,
            load_qpos_adr=int(model.jnt_qposadr[joint]) if joint >= 0 else -1,
            load_dof_adr=int(model.jnt_dofadr[joint]) if joint >= 0 else -1,
            position_sensor_adr=int(model.sensor_adr[position]) if position >= 0 else -1,
            plate_geom_id=named(mujoco.mjtObj.mjOBJ_GEOM, PLATE_GEOM),
            hook_geom_id=named(mujoco.mjtObj.mjOBJ_GEOM, HOOK_GEOM),
            rest_length_m=rest,
            timestep_s=float(model.opt.timestep),
        )
