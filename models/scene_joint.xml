<!--
  Joint scene: a link on a hinge, moved by two antagonistic SMA bundles around a pulley.

  The hinge "elbow" turns about -y at the world point (0, 0, 0.3); at 0 the link points
  along +x (horizontal, where gravity's torque is largest) and a positive angle lifts
  its tip (flexion). The pulley, a cylinder of radius r = 5 mm on the link at the hinge
  axis, is the moment arm. The flexor runs along the top of the upper arm (z = +r), wraps
  over the pulley and is inserted on its rim at the front (+x); the extensor runs along
  the bottom (z = -r) and wraps under it to the front. So the flexor shortens and the
  extensor lengthens by r per radian of flexion, exactly, while both stay wrapped. The
  insertion sites stand 0.5 mm off the rim (a wire end on the surface itself is
  inside the geom for MuJoCo's wrapping, which then takes the straight line).

  smamuscle.physics.joint.build_joint_spec(n_units, wire_length_m) places the origin
  sites so that each wire is wire_length_m long at angle 0 (a straight run to the
  pulley's tangent, an arc, and the short run off it to the insertion), and attaches the bundles "flexor" and "extensor"
  (smamuscle.physics.attach_bundle), each with its load cell. Loaded on its own this
  file is the limb without wires. Units SI; values and sources: models/README.md.
-->
<mujoco model="sma_joint">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6"/>
    <global azimuth="90" elevation="-10"/>
  </visual>
  <statistic center="-0.02 0 0.3" extent="0.25"/>

  <worldbody>
    <light name="key_light" pos="0 -0.5 0.8" dir="0 0.5 -0.6" directional="true" castshadow="false"/>
    <camera name="side" pos="-0.02 -0.45 0.32" xyaxes="1 0 0 0 0 1"/>

    <!-- The upper arm: fixed, along -x from the hinge; the wires start at its far end. -->
    <body name="upper_arm" pos="0 0 0.3">
      <geom name="upper_arm_geom" type="box" pos="-0.055 0 0" size="0.045 0.012 0.003" rgba="0.55 0.57 0.6 1" contype="0" conaffinity="0" mass="0"/>
      <site name="flexor_origin" pos="-0.0921460183660255 0.004 0.005" size="0.0006" group="3"/>
      <site name="extensor_origin" pos="-0.0921460183660255 -0.004 -0.005" size="0.0006" group="3"/>
    </body>

    <!-- The link (forearm, finger): 20 g, its centre of mass 50 mm out; inertia of a
         uniform 0.1 m rod about its centre (m l^2 / 12), so 6.7e-5 kg m^2 about the hinge. -->
    <body name="link" pos="0 0 0.3">
      <!-- damping 0.004 N m s / rad: about 0.1 of critical for the link on austenite
           wires (2 I omega = 0.04); 3 % of one bundle's torque at 1 rad/s. Limits
           +-25 deg: the wires' +-2.2 mm around their installed strain; a stiff limit
           (5 ms time constant, impedance up to 0.99) holds a bundle's full pull. -->
      <joint name="elbow" type="hinge" axis="0 -1 0" limited="true" range="-0.4363323129985824 0.4363323129985824" damping="0.004" solreflimit="0.005 1" solimplimit="0.95 0.99 0.001"/>
      <inertial pos="0.05 0 0" mass="0.02" diaginertia="2e-7 1.667e-5 1.667e-5"/>
      <geom name="pulley" type="cylinder" size="0.005 0.008" quat="0.7071067811865476 0.7071067811865476 0 0" rgba="0.75 0.6 0.3 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="link_geom" type="capsule" fromto="0.008 0 0 0.1 0 0" size="0.004" rgba="0.35 0.45 0.7 1" contype="0" conaffinity="0" mass="0"/>
      <site name="flexor_insertion" pos="0.0055 0.004 0" size="0.0006" group="3"/>
      <site name="extensor_insertion" pos="0.0055 -0.004 0" size="0.0006" group="3"/>
      <!-- Side sites: each bundle wraps on its own side of the pulley (over it, under it)
           over the whole range, where the shortest way round would switch sides. -->
      <site name="flexor_side" pos="0.0070710678 0.004 0.0070710678" size="0.0005" group="4"/>
      <site name="extensor_side" pos="0.0070710678 -0.004 -0.0070710678" size="0.0005" group="4"/>
      <site name="tip" pos="0.1 0 0" size="0.002"/>
    </body>
  </worldbody>

  <sensor>
    <jointpos name="joint_angle" joint="elbow"/>
  </sensor>
</mujoco>
