"""Build the MuJoCo model of the SMA muscle in one of its test rigs.

One template, ``models/muscle.xml``, holds the anchor plate, the hook plate and ONE
wire unit (``unit_000_*``: two sites, a spatial tendon, a tension actuator, a length
and a force sensor). :func:`build_spec` copies that unit ``n_units`` times, lays the
wires out on a square grid and places the muscle in a scene file
(``models/scene_<scene>.xml``), which marks where the two plates go with
``<attach model="muscle" body="plate"/>`` and ``<attach model="muscle" body="hook"/>``.
The builder resolves those two attachments itself (MuJoCo's own attach of two bodies
of one model forces a name prefix and writes its default classes twice), so the
compiled names are plain: ``unit_007_wire``, ``plate``, ``hook``, ``load_cell``.

Scene files carry PER-UNIT rig values for one wire of ``REFERENCE_WIRE_LENGTH_M``;
the builder scales them (mass, inertia, damping, stiffness by ``n_units``; lengths by
``wire_length_m``). Conventions, units and sources: ``models/README.md``.

The plant writes wire tensions to ``ctrl`` (newtons, >= 0, positive pulls the plates
together) and reads wire lengths from ``ten_length``; :class:`BundleIndex` resolves
every index once, so the plant's loop never looks a name up. Compute each step's
tension from the CURRENT lengths (``mj_step1`` / ctrl / ``mj_step2``, or
``mujoco.batch.Batch.step(stage=mjSTAGE_VEL)``): the lengths ``mj_step`` leaves behind
are one step old, and that lag destabilises the load on stiff wires (models/README.md,
"Time step and the plant's coupling").
"""
from __future__ import annotations

import copy
import importlib.resources
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

SCENES = ("isometric", "isotonic", "spring")
MUSCLE_MODEL = "muscle"
PLATE_BODY, HOOK_BODY, LOAD_CELL_SENSOR = "plate", "hook", "load_cell"
PLATE_GEOM, HOOK_GEOM, POSITION_SENSOR = "plate_geom", "hook_geom", "load_position"
TEMPLATE_PREFIX = "unit_000_"
#: The wire length the scene files are written for (their per-unit rig values).
REFERENCE_WIRE_LENGTH_M = 0.1
#: Component of the load-cell force sensor along the wires (site z axis, plate -> hook);
#: positive when the wires pull.
LOAD_CELL_AXIS = 2
_GLOBAL_SECTIONS = ("compiler", "option", "size", "visual", "statistic")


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
    """Name prefix of unit ``unit``: ``unit_007_`` (at least 3 digits, more if needed)."""
    return f"unit_{unit:0{_digits(n_units)}d}_"


def _digits(n_units: int) -> int:
    return max(3, len(str(n_units - 1)))


def build_spec(scene: str = "isometric", n_units: int = 50, wire_length_m: float = 0.1, *,
               wire_pitch_m: float = 0.002, timestep_s: float | None = None,
               load_mass_kg: float | None = None, n_wires: int | None = None) -> mujoco.MjSpec:
    """The MjSpec of an ``n_units``-wire muscle in rig ``scene``.

    Parameters
    ----------
    scene : {"isometric", "isotonic", "spring"}
        ``isometric``: hook welded to the world through the load cell.
        ``isotonic``: hook carries a hanging mass on a damped vertical slide.
        ``spring``: hook rides a slide against a pre-loaded bias spring.
    n_units : int
        Number of parallel wires (motor units), >= 1.
    wire_length_m : float
        Wire length at the reference configuration (slide coordinate 0).
    wire_pitch_m : float
        Spacing of the square wire grid (visual and geometric only: the wires are
        parallel, so it does not change the mechanics).
    timestep_s : float, optional
        Physics step; default the scene file's (1 ms, see models/README.md).
    load_mass_kg : float, optional
        Moving mass of the isotonic/spring load; default 60 g per wire.
    n_wires : int, optional
        Wires the rig is sized for (its load scales with them), when each of the
        ``n_units`` tendons is a fascicle of several parallel wires; default ``n_units``
        (one tendon per wire).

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

    xml = _compose(scene, n_units)
    spec = mujoco.MjSpec.from_string(xml)
    if timestep_s is not None:
        spec.option.timestep = timestep_s
    _place_units(spec, n_units, wire_pitch_m, n_wires)
    spec.body(PLATE_BODY).pos[2] = wire_length_m
    _scale_load(spec, n_wires, wire_length_m / REFERENCE_WIRE_LENGTH_M, load_mass_kg)
    return spec


def build_model(scene: str = "isometric", n_units: int = 50, wire_length_m: float = 0.1, *,
                wire_pitch_m: float = 0.002, timestep_s: float | None = None,
                load_mass_kg: float | None = None, n_wires: int | None = None) -> mujoco.MjModel:
    """Compile :func:`build_spec` (same arguments) and check every wire's rest length."""
    model = build_spec(scene, n_units, wire_length_m, wire_pitch_m=wire_pitch_m,
                       timestep_s=timestep_s, load_mass_kg=load_mass_kg, n_wires=n_wires).compile()
    index = BundleIndex.from_model(model)
    if not np.allclose(index.rest_length_m, wire_length_m, rtol=1e-9, atol=0.0):
        raise ValueError(f"scene {scene!r} is malformed: wire rest lengths "
                         f"{index.rest_length_m.min()}..{index.rest_length_m.max()} m != "
                         f"{wire_length_m} m; the frame holding the plate must have its origin "
                         "at the hook's reference position")
    return model


# --- composition (XML) ---------------------------------------------------------------

def _child(element: ET.Element, tag: str) -> ET.Element:
    """The first ``tag`` child of ``element``; a ValueError names it if there is none."""
    found = element.find(tag)
    if found is None:
        raise ValueError(f"<{element.tag}> has no <{tag}>; the scene and muscle templates need one")
    return found


def _compose(scene: str, n_units: int) -> str:
    """The scene's XML with the n-unit muscle in place of its two <attach> elements."""
    folder = models_dir()
    scene_root = ET.fromstring((folder / f"scene_{scene}.xml").read_text())
    models = {m.get("name", ""): m for m in scene_root.iterfind("asset/model")}
    if set(models) != {MUSCLE_MODEL}:
        raise ValueError(f"scene_{scene}.xml must declare exactly one model asset named "
                         f"{MUSCLE_MODEL!r}, found {sorted(models)}")
    muscle_root = ET.fromstring((folder / models[MUSCLE_MODEL].get("file", "")).read_text())
    _replicate_units(muscle_root, n_units)

    bodies = {b.get("name", ""): b for b in _child(muscle_root, "worldbody").findall("body")}
    parents = {child: parent for parent in scene_root.iter() for child in parent}
    attached = []
    for attach in list(scene_root.iter("attach")):
        name = attach.get("body", "")
        if attach.get("model") != MUSCLE_MODEL or name not in bodies or name in attached:
            raise ValueError(f"scene_{scene}.xml: each <attach> must name model "
                             f"{MUSCLE_MODEL!r} and one of the bodies {sorted(bodies)} once")
        parent = parents[attach]
        position = list(parent).index(attach)
        parent.remove(attach)
        parent.insert(position, bodies[name])
        attached.append(name)
    if sorted(attached) != sorted(bodies):
        raise ValueError(f"scene_{scene}.xml attaches {sorted(attached)}; "
                         f"it must attach every muscle body {sorted(bodies)}")

    assets = _child(scene_root, "asset")
    assets.remove(models[MUSCLE_MODEL])
    if len(assets) == 0:
        scene_root.remove(assets)
    for section in muscle_root:
        if section.tag == "worldbody":
            continue
        if section.tag in _GLOBAL_SECTIONS:
            raise ValueError(f"muscle template must not set <{section.tag}>; scenes own it")
        target = scene_root.find(section.tag)
        if target is None:
            target = ET.SubElement(scene_root, section.tag)
        target.extend(list(section))
    return ET.tostring(scene_root, encoding="unicode")


def _replicate_units(root: ET.Element, n_units: int) -> None:
    """Copy every element named ``unit_000_*`` in place, once per unit, renaming it and
    every reference to a ``unit_000_*`` name inside it."""
    template = [(parent, child) for parent in root.iter() for child in parent
                if child.get("name", "").startswith(TEMPLATE_PREFIX)]
    for parent, child in template:
        position = list(parent).index(child)
        copies = [copy.deepcopy(child) for _ in range(n_units)]
        for unit, element in enumerate(copies):
            prefix = unit_prefix(unit, n_units)
            for node in element.iter():
                for key, value in node.attrib.items():
                    if value.startswith(TEMPLATE_PREFIX):
                        node.set(key, prefix + value[len(TEMPLATE_PREFIX):])
        parent.remove(child)
        for offset, element in enumerate(copies):
            parent.insert(position + offset, element)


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


def _place_units(spec: mujoco.MjSpec, n_units: int, wire_pitch_m: float, n_wires: int) -> None:
    """Tendons on the grid; plates sized for the grid of all ``n_wires`` (their mass with them)."""
    offsets = grid_offsets(n_units, wire_pitch_m)
    prefixes = [unit_prefix(k, n_units) for k in range(n_units)]
    unit_of = {p: k for k, p in enumerate(prefixes)}
    width = len(prefixes[0])
    for site in spec.sites:
        k = unit_of.get(site.name[:width])
        if k is not None:
            site.pos = site.pos + offsets[k]
    # Plates cover the grid of every wire with a margin of 1.5 pitches.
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

def wire_jacobian(model: mujoco.MjModel) -> np.ndarray:
    """(n_units, nv): d(wire length)/dq at the reference configuration (central differences)."""
    index = BundleIndex.from_model(model)
    data = mujoco.MjData(model)
    jacobian = np.empty((index.n_units, model.nv))
    h = 1e-7 * REFERENCE_WIRE_LENGTH_M
    for dof in range(model.nv):
        lengths = []
        for sign in (1.0, -1.0):
            mujoco.mj_resetData(model, data)
            velocity = np.zeros(model.nv)
            velocity[dof] = sign * h
            mujoco.mj_integratePos(model, data.qpos, velocity, 1.0)
            mujoco.mj_fwdPosition(model, data)
            lengths.append(data.ten_length[index.tendon_ids].copy())
        jacobian[:, dof] = (lengths[0] - lengths[1]) / (2 * h)
    return jacobian


def bias_tension_N(model: mujoco.MjModel, wires_per_tendon=1) -> float:
    """The tension each wire carries when the bundle holds the load at the reference,
    at rest (the hanging weight, the bias spring's preload); 0 in the isometric rig.
    ``wires_per_tendon`` (one value per tendon, or one for all): the wires of each
    fascicle, which share its tendon's length and add their tensions."""
    if model.nv == 0:
        return 0.0
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    load = data.qfrc_bias - data.qfrc_passive            # what the wires must supply
    jacobian = wire_jacobian(model)
    weights = np.broadcast_to(np.asarray(wires_per_tendon, dtype=float), jacobian.shape[:1])
    per_tension = -(weights[:, None] * jacobian).sum(axis=0)   # a tension t in every wire pulls t·Σ n_f(−J_f)
    return float(np.linalg.lstsq(per_tension[:, None], load, rcond=None)[0][0])


def fastest_mode_rad_s(model: mujoco.MjModel, wire_stiffness_N_m) -> float:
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
    jacobian = wire_jacobian(model)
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
    """Indices of a compiled muscle model, resolved once from names.

    All per-unit arrays are ``(n_units,)`` in unit order; in models built here each
    is a contiguous ascending range (so ``ids[0]:ids[-1] + 1`` is an equivalent slice).

    Attributes
    ----------
    actuator_ids : ctrl / actuator_force columns of the wire tensions (N, >= 0 pulls).
    tendon_ids : ten_length / ten_velocity columns of the wires (m, m/s).
    length_sensor_adr, force_sensor_adr : sensordata indices of ``unit_*_len`` and
        ``unit_*_frc``.
    anchor_site_ids, hook_site_ids : the wire end sites ``unit_*_anchor``, ``unit_*_hook``.
    load_cell_adr : sensordata index of the load cell's axial component (component
        ``LOAD_CELL_AXIS`` of sensor ``load_cell``); positive = wires pulling, equal to
        the sum of wire tensions when the load is at rest.
    hook_body_id, load_body_id : the hook plate and the body carrying it (0 = world in
        the isometric scene).
    load_joint_id, load_qpos_adr, load_dof_adr : the load's slide (-1 if none);
        positive = toward the plate (wire contraction).
    position_sensor_adr : sensordata index of ``load_position`` (the slide, m), -1 if none.
    plate_geom_id, hook_geom_id : the two plates' box geoms.
    rest_length_m : wire lengths at the reference configuration (model.tendon_length0).
    timestep_s : the physics step.
    """

    n_units: int
    actuator_ids: np.ndarray
    tendon_ids: np.ndarray
    length_sensor_adr: np.ndarray
    force_sensor_adr: np.ndarray
    anchor_site_ids: np.ndarray
    hook_site_ids: np.ndarray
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
    def from_model(cls, model: mujoco.MjModel) -> BundleIndex:
        """Resolve the names of a model from :func:`build_model`."""
        pattern = re.compile(r"^unit_(\d+)_act$")
        units = sorted((int(match.group(1)), match.group(0)[:-3])
                       for i in range(model.nu)
                       if (match := pattern.match(model.actuator(i).name)))
        if not units or [k for k, _ in units] != list(range(len(units))):
            raise ValueError("model has no wire units unit_000_act ... numbered 0..n-1; "
                             "build it with smamuscle.physics.mjcf.build_model")

        def ids(kind: mujoco.mjtObj, suffix: str) -> list[int]:
            found = [mujoco.mj_name2id(model, kind, prefix + suffix) for _, prefix in units]
            if min(found) < 0:
                raise ValueError(f"model lacks some wire element *_{suffix}")
            return found

        tendons = ids(mujoco.mjtObj.mjOBJ_TENDON, "wire")
        sensor = mujoco.mjtObj.mjOBJ_SENSOR
        load_cell = mujoco.mj_name2id(model, sensor, LOAD_CELL_SENSOR)
        hook = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, HOOK_BODY)
        geoms = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in (PLATE_GEOM, HOOK_GEOM)]
        if load_cell < 0 or hook < 0 or min(geoms) < 0:
            raise ValueError("model lacks the load_cell sensor, the hook body or a plate geom")
        position = mujoco.mj_name2id(model, sensor, POSITION_SENSOR)
        load = int(model.body_parentid[hook])
        joint = int(model.body_jntadr[load]) if load > 0 and model.body_jntnum[load] else -1
        rest = np.array(model.tendon_length0[tendons])
        rest.setflags(write=False)
        return cls(
            n_units=len(units),
            actuator_ids=_frozen(ids(mujoco.mjtObj.mjOBJ_ACTUATOR, "act")),
            tendon_ids=_frozen(tendons),
            length_sensor_adr=_frozen(model.sensor_adr[ids(sensor, "len")]),
            force_sensor_adr=_frozen(model.sensor_adr[ids(sensor, "frc")]),
            anchor_site_ids=_frozen(ids(mujoco.mjtObj.mjOBJ_SITE, "anchor")),
            hook_site_ids=_frozen(ids(mujoco.mjtObj.mjOBJ_SITE, "hook")),
            load_cell_adr=int(model.sensor_adr[load_cell]) + LOAD_CELL_AXIS,
            hook_body_id=hook,
            load_body_id=load,
            load_joint_id=joint,
            load_qpos_adr=int(model.jnt_qposadr[joint]) if joint >= 0 else -1,
            load_dof_adr=int(model.jnt_dofadr[joint]) if joint >= 0 else -1,
            position_sensor_adr=int(model.sensor_adr[position]) if position >= 0 else -1,
            plate_geom_id=geoms[0],
            hook_geom_id=geoms[1],
            rest_length_m=rest,
            timestep_s=float(model.opt.timestep),
        )
