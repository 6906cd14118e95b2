<!--
  Isometric scene: the hook plate is welded to the world, so the wires keep their
  length (strain is set by the wire's own contraction only) and the bundle's load cell
  (sensor "muscle/load_cell", z component, on its mount at the plate) reads the sum of
  the wire tensions.

  Built by smamuscle.physics.mjcf.build_spec("isometric", n_units, wire_length_m), which
  attaches the bundle; loaded on its own this file is the rig without wires.
  Units SI; see models/README.md.
-->
<mujoco model="sma_muscle_isometric">
  <compiler angle="radian"/>
  <!-- 1 ms step: see models/README.md ("Time step"). No contacts in these rigs. -->
  <option timestep="0.001" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6"/>
    <global azimuth="135" elevation="-15"/>
  </visual>
  <statistic center="0 0 0.35" extent="0.25"/>

  <asset>
    <texture name="grid_texture" type="2d" builtin="checker" rgb1="0.25 0.27 0.3" rgb2="0.3 0.32 0.35" width="256" height="256"/>
    <material name="floor_material" texture="grid_texture" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light name="key_light" pos="0.3 -0.3 1.0" dir="-0.3 0.3 -1" directional="true" castshadow="false"/>
    <camera name="overview" pos="0.2 -0.2 0.4" xyaxes="0.707 0.707 0 -0.192 0.192 0.962"/>
    <geom name="floor" type="plane" size="0.5 0.5 0.01" material="floor_material" contype="0" conaffinity="0"/>

    <!-- Origin of this frame = the hook's position; the plate is wire_length_m above. -->
    <frame name="muscle_mount" pos="0 0 0.3">
      <!-- The anchor plate (fixed): the wires start at site muscle_origin on its lower face;
           build_spec sets its height to wire_length_m and adds the bundle. -->
      <body name="plate" pos="0 0 0.1">
        <geom name="plate_geom" type="box" size="0.003 0.003 0.0015" pos="0 0 0.0015" density="2700" contype="0" conaffinity="0" rgba="0.55 0.57 0.6 1"/>
        <site name="muscle_origin" pos="0 0 0" size="0.0003" group="3"/>
      </body>
      <!-- The hook plate: the far end of every wire (site muscle_insertion on its upper
           face). Joint-less and massless: its mass is part of the load. -->
      <body name="hook" pos="0 0 0">
        <geom name="hook_geom" type="box" size="0.003 0.003 0.0015" pos="0 0 -0.0015" mass="0" contype="0" conaffinity="0" rgba="0.55 0.57 0.6 1"/>
        <site name="muscle_insertion" pos="0 0 0" size="0.0003" group="3"/>
      </body>
      <!-- The coupling of the hook to the world (visual). -->
      <geom name="hook_coupling" type="cylinder" pos="0 0 -0.009" size="0.006 0.006" rgba="0.2 0.35 0.6 1" contype="0" conaffinity="0"/>
      <geom name="hook_post" type="cylinder" fromto="0 0 -0.015 0 0 -0.3" size="0.003" rgba="0.3 0.3 0.32 1" contype="0" conaffinity="0"/>
    </frame>
  </worldbody>
</mujoco>
