"""The joint scene: a link on a hinge, moved by a flexor and an extensor bundle.

``models/scene_joint.xml`` holds the limb: the fixed upper arm, the hinge ``elbow``
(+ = flexion, the link's tip up), the link, and the pulley on the link at the hinge
axis, whose radius is the moment arm. :func:`build_joint_spec` places the two origin
sites so that each wire is ``wire_length_m`` long at angle 0 and attaches the bundles
:data:`BUNDLES` with :func:`~smamuscle.physics.mjcf.attach_bundle`: the flexor over the
pulley, the extensor under it, so that their lengths are L ∓ r θ.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from . import mjcf
from .wire import WireParams

SCENE, SCENE_FILE = "joint", "scene_joint.xml"
#: the strain both antagonists are installed at, at angle 0: half of Flexinol's 4 %
#: recommended cyclic strain, so that either can recover 2 % (23° of the joint at r = 5 mm)
#: while its antagonist is stretched by as much
INSTALLED_STRAIN = 0.02
#: the most a joint's wires may be installed at (`joint_pre_strain_percent`): Flexinol's 4 % cyclic strain
MAX_PRE_STRAIN = 0.04
#: the bundles, in the order of their tendons, broadcasts and force outputs
BUNDLES = ("flexor", "extensor")
JOINT, ANGLE_SENSOR, PULLEY = "elbow", "joint_angle", "pulley"
#: what recordings draw: the fixed upper arm (the anchor) and the moving link (the hook)
DRAWN_GEOMS = ("upper_arm_geom", "link_geom")


def build_joint_spec(n_units: int = 20, wire_length_m: float = 0.1, *, fascicles: int | None = None,
                     wire: WireParams | None = None, timestep_s: float | None = None,
                     spring_N_m_per_rad: float = 0.0) -> tuple[mujoco.MjSpec, dict[str, mjcf.AttachedBundle]]:
    """The joint with ``n_units`` wires in each bundle and a return spring of
    ``spring_N_m_per_rad`` on the hinge (relaxed at 0); returns the spec and the bundles' handles."""
    for name, value in (("wire_length_m", wire_length_m), ("timestep_s", timestep_s)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if not (math.isfinite(spring_N_m_per_rad) and spring_N_m_per_rad >= 0):
        raise ValueError(f"spring_N_m_per_rad must be a finite number >= 0, got {spring_N_m_per_rad!r}")
    spec = mujoco.MjSpec.from_string((mjcf.models_dir() / SCENE_FILE).read_text())
    if timestep_s is not None:
        spec.option.timestep = timestep_s
    spec.joint(JOINT).stiffness[0] = spring_N_m_per_rad          # its springref is 0
    handles = {name: _attach(spec, name, wire_length_m, n_units, wire, fascicles) for name in BUNDLES}
    return spec, handles


def _attach(spec: mujoco.MjSpec, name: str, wire_length_m: float, n_units: int, wire, fascicles
            ) -> mjcf.AttachedBundle:
    """Bundle ``name``, its origin placed on the upper arm's x axis so that the wire is
    ``wire_length_m`` long at angle 0: its straight run to the pulley's tangent above (or
    below) the hinge at x = 0, plus the way around the pulley to the insertion."""
    origin, via = spec.site(f"{name}_origin"), ((PULLEY, f"{name}_side"),)
    around = _path_length_m(spec, name) + origin.pos[0]         # the path less its straight run
    if not wire_length_m > around:
        raise ValueError(f"wire_length_m={wire_length_m} is shorter than the wire's way around the pulley "
                         f"({around * 1e3:.1f} mm)")
    origin.pos[0] = -(wire_length_m - around)
    return mjcf.attach_bundle(spec, name, origin=f"{name}_origin", insertion=f"{name}_insertion", n_units=n_units,
                              via=via, wire=wire, fascicles=fascicles)


def _path_length_m(spec: mujoco.MjSpec, name: str) -> float:
    """The length at angle 0 of a wire from bundle ``name``'s origin around the pulley."""
    probe = spec.copy()
    tendon = probe.add_tendon(name="probe")
    tendon.wrap_site(f"{name}_origin")
    tendon.wrap_geom(PULLEY, f"{name}_side")
    tendon.wrap_site(f"{name}_insertion")
    model = probe.compile()
    data = mujoco.MjData(model)
    mujoco.mj_fwdPosition(model, data)
    return float(data.ten_length[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, "probe")])


def build_joint_model(n_units: int = 20, wire_length_m: float = 0.1, **options
                      ) -> tuple[mujoco.MjModel, dict[str, mjcf.AttachedBundle]]:
    """Compile :func:`build_joint_spec` (same arguments) and check every wire's rest length."""
    spec, handles = build_joint_spec(n_units, wire_length_m, **options)
    model = spec.compile()
    for handle in handles.values():
        rest = handle.index(model).rest_length_m
        if not np.allclose(rest, wire_length_m, rtol=1e-9, atol=0.0):
            raise ValueError(f"the joint scene is malformed: {handle.name} rest lengths {rest.min()}..{rest.max()} m "
                             f"!= {wire_length_m} m; the origin sites must lie on the pulley's tangents")
    return model, handles


def moment_arm_m(spec: mujoco.MjSpec) -> float:
    """The pulley's radius: each bundle's moment arm about the hinge."""
    return float(spec.geom(PULLEY).size[0])


def gravity_torque_N_m(model: mujoco.MjModel, angle_rad: float) -> float:
    """Gravity's torque on the link at ``angle_rad`` (+ = flexion): what the bundles must supply to hold
    it still there, besides a spring's."""
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, JOINT)]] = angle_rad
    mujoco.mj_forward(model, data)
    return float(data.qfrc_bias[model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, JOINT)]])
