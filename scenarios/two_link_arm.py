"""Your own model: a two-link planar arm written here, its elbow turned by two SMA bundles.

    smamuscle run scenarios/two_link_arm.py [--set amplitude_deg=8 --set frequency_Hz=0.05 ...]

The arm lies flat on a table (its hinges vertical, so gravity loads neither): a sprung
shoulder and an elbow with a 5 mm pulley. attach_bundle puts a flexor and an extensor of
50 wires each between sites of the upper arm and the forearm, over and under the pulley;
the wires are cut to their paths in this pose (0.1 m) and installed at 2 % strain. The
upper arm moves too, so the fastest mode is faster than the built-in joint's (2/ω = 2.85
ms); the physics step is the joint's converged 1 ms. The
joint controller (docs/design.md, "The joint controller") makes the elbow angle (the
jointpos sensor `joint_angle`) track a sine, with every parameter of `sma-joint-sine` but the built-in joint's
`joint_spring_N_m_per_rad` and `joint_pre_strain_percent` (a spring of yours goes on the model's joint and
into its `Limb`, your wires' pre-strain into `user_joint`; `smamuscle params scenarios/two_link_arm.py`).
"""
import mujoco

from smamuscle import controllers
from smamuscle.joint_control import Limb
from smamuscle.physics import attach_bundle, rigs
from smamuscle.physics.bundle import UserScene
from smamuscle.scenario import ANGLE_SINE, compose

#: the shoulder at the origin, the upper arm 0.2 m along x to the elbow, the forearm 0.1 m on;
#: both hinges about z (+ = counter-clockwise from above); the wires' sites around the elbow
ARM = """
<mujoco model="two_link_arm">
  <option timestep="0.004" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="upper_arm">
      <joint name="shoulder" type="hinge" axis="0 0 1" stiffness="0.5" damping="0.02"/>
      <inertial pos="0.1 0 0" mass="0.05" diaginertia="1e-6 1.7e-4 1.7e-4"/>
      <geom type="capsule" fromto="0 0 0 0.19 0 0" size="0.006" contype="0" conaffinity="0" mass="0"/>
      <site name="flexor_origin" pos="0.1079967712 0.005 -0.004" size="0.0006"/>
      <site name="extensor_origin" pos="0.1079967712 -0.005 0.004" size="0.0006"/>
      <body name="forearm" pos="0.2 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" limited="true" range="-25 25" damping="0.004"
               solreflimit="0.005 1" solimplimit="0.95 0.99 0.001"/>
        <inertial pos="0.05 0 0" mass="0.02" diaginertia="2e-7 1.667e-5 1.667e-5"/>
        <geom name="pulley" type="cylinder" size="0.005 0.008" contype="0" conaffinity="0" mass="0"/>
        <geom type="capsule" fromto="0.008 0 0 0.1 0 0" size="0.004" contype="0" conaffinity="0" mass="0"/>
        <site name="flexor_insertion" pos="0.0055 0 -0.004" size="0.0006"/>
        <site name="extensor_insertion" pos="0.0055 0 0.004" size="0.0006"/>
        <site name="flexor_side" pos="0.0070710678 0.0070710678 -0.004" size="0.0005"/>
        <site name="extensor_side" pos="0.0070710678 -0.0070710678 0.004" size="0.0005"/>
      </body>
    </body>
  </worldbody>
  <sensor>
    <jointpos name="joint_angle" joint="elbow"/>
  </sensor>
</mujoco>
"""

spec = mujoco.MjSpec.from_string(ARM)
flexor, extensor = (attach_bundle(spec, side, origin=f"{side}_origin", insertion=f"{side}_insertion", n_units=50,
                                  via=(("pulley", f"{side}_side"),)) for side in ("flexor", "extensor"))
arm = UserScene.of(spec, flexor, extensor, name="two-link arm")
plant = rigs.user_joint(arm, Limb(moment_arm_m=0.005, level_gravity_torque_N_m=0.0))    # flat: no gravity torque
SCENARIO = compose("two-link-arm", "the elbow of a two-link planar arm of the user's, turned by SMA bundles, "
                   "tracks a sine", plant, controllers.RECIPES["joint"], ANGLE_SINE, preview_steps=1,
                   physics_step_s=0.001)        # the joint's converged step (its fastest mode: 701 rad/s)
