<!--
  Isotonic scene: a mass hangs from the hook under gravity on a vertical slide. The
  wires carry its weight; when they contract they lift it, so the wire strain follows
  the load's position. The bundle's load cell (sensor "muscle/load_cell", on its
  massless mount at the plate) reads the wire force (= the weight at rest, plus inertia
  and guide damping while it moves). Sensor "load_position" is the slide coordinate.

  PER-UNIT values: the numbers below describe the rig for ONE wire of 0.1 m (this file
  loaded on its own). build_spec(n_units=N, wire_length_m=L) multiplies the load mass,
  inertia and slide damping by N and the slide range by L / 0.1 m; see models/README.md.
-->
<mujoco model="sma_muscle_isotonic">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6"/>
    <global azimuth="135" elevation="-15"/>
  </visual>
  <statistic center="0 0 0.3" extent="0.3"/>

  <asset>
    <texture name="grid_texture" type="2d" builtin="checker" rgb1="0.25 0.27 0.3" rgb2="0.3 0.32 0.35" width="256" height="256"/>
    <material name="floor_material" texture="grid_texture" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light name="key_light" pos="0.3 -0.3 1.0" dir="-0.3 0.3 -1" directional="true" castshadow="false"/>
    <camera name="overview" pos="0.2 -0.2 0.4" xyaxes="0.707 0.707 0 -0.192 0.192 0.962"/>
    <geom name="floor" type="plane" size="0.5 0.5 0.01" material="floor_material" contype="0" conaffinity="0"/>

    <!-- Origin of this frame = the hook's reference position (load_slide = 0). -->
    <frame name="muscle_mount" pos="0 0 0.3">
      <!-- The anchor plate (fixed): the wires start at site muscle_origin on its lower face;
           build_spec sets its height to wire_length_m and adds the bundle. -->
      <body name="plate" pos="0 0 0.1">
        <geom name="plate_geom" type="box" size="0.003 0.003 0.0015" pos="0 0 0.0015" density="2700" contype="0" conaffinity="0" rgba="0.55 0.57 0.6 1"/>
        <site name="muscle_origin" pos="0 0 0" size="0.0003" group="3"/>
      </body>
    </frame>

    <!-- The hanging load, starting with the hook at the reference position. -->
    <body name="load" pos="0 0 0.3">
      <!-- range: +-10 % of the wire length (beyond the 6.7 % transformation strain)
           catches a slack bundle. damping: a viscous guide, 4 N s/m per unit, which
           damps the load-on-wires oscillation (about 0.1 of critical with austenite
           wires) and costs < 0.02 N per unit at SMA stroke speeds (~4 mm/s). -->
      <joint name="load_slide" type="slide" axis="0 0 1" limited="true" range="-0.01 0.01" damping="4"/>
      <!-- 60 g per unit: 0.589 N per wire = 75 MPa on d = 0.1 mm when all wires share
           it (the ~70 MPa reset bias of Flexinol); 50 units: 3.0 kg, 29.4 N. -->
      <inertial pos="0 0 -0.03" mass="0.06" diaginertia="2e-5 2e-5 1e-5"/>
      <!-- The hook plate: the far end of every wire (site muscle_insertion on its upper
           face). Joint-less and massless: its mass is part of the load. -->
      <body name="hook" pos="0 0 0">
        <geom name="hook_geom" type="box" size="0.003 0.003 0.0015" pos="0 0 -0.0015" mass="0" contype="0" conaffinity="0" rgba="0.55 0.57 0.6 1"/>
        <site name="muscle_insertion" pos="0 0 0" size="0.0003" group="3"/>
      </body>
      <geom name="hook_coupling" type="cylinder" pos="0 0 -0.009" size="0.006 0.006" rgba="0.2 0.35 0.6 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="load_rod" type="cylinder" fromto="0 0 -0.015 0 0 -0.03" size="0.002" rgba="0.6 0.6 0.6 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="load_weight" type="cylinder" pos="0 0 -0.05" size="0.025 0.02" rgba="0.35 0.35 0.38 1" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>

  <sensor>
    <jointpos name="load_position" joint="load_slide"/>
  </sensor>
</mujoco>
