<!--
  Spring-loaded scene: the hook rides a slide against a pre-loaded bias spring that
  pulls it away from the plate, as in a bias-spring SMA actuator. The spring resets
  (stretches) the cool martensite wires and pre-tensions them; a hot wire contracts
  against a rising spring force. The bench is horizontal in reality, so gravity (which
  the guide carries) is left out. The load cell reads the wire force, which at rest
  equals the spring force; sensor "load_position" is the slide coordinate (+ = toward
  the plate = wire contraction).

  PER-UNIT values for ONE wire of 0.1 m (this file loaded on its own). build_spec
  (n_units=N, wire_length_m=L) multiplies the carriage mass, inertia, slide damping and
  spring stiffness by N, the slide range and spring reference by L / 0.1 m and the
  stiffness by 0.1 m / L (same preload and same force at the same strain); see
  models/README.md.
-->
<mujoco model="sma_muscle_spring">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 0">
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

    <!-- Origin of this frame = the hook's reference position (bias_slide = 0). -->
    <frame name="muscle_mount" pos="0 0 0.3">
      <!-- The anchor plate (fixed): the wires start at site muscle_origin on its lower face;
           build_spec sets its height to wire_length_m and adds the bundle. -->
      <body name="plate" pos="0 0 0.1">
        <geom name="plate_geom" type="box" size="0.003 0.003 0.0015" pos="0 0 0.0015" density="2700" contype="0" conaffinity="0" rgba="0.55 0.57 0.6 1"/>
        <site name="muscle_origin" pos="0 0 0" size="0.0003" group="3"/>
      </body>
      <!-- Spring seat, fixed to the world (visual). -->
      <geom name="spring_seat" type="box" pos="0 0 -0.06" size="0.012 0.012 0.002" rgba="0.3 0.3 0.32 1" contype="0" conaffinity="0"/>
    </frame>

    <body name="carriage" pos="0 0 0.3">
      <!-- Bias spring (linear joint spring): 200 N/m per unit with its free length
           2.75 mm below the reference, i.e. 0.55 N per unit (70 MPa on d = 0.1 mm, the
           Flexinol reset bias) at the reference position, rising to 1.35 N per unit
           (172 MPa, the rated pull) at 4 % contraction (+4 mm). range: +-10 % of the
           wire length. damping: 4 N s/m per unit (as the isotonic guide). -->
      <joint name="bias_slide" type="slide" axis="0 0 1" limited="true" range="-0.01 0.01"
             stiffness="200" springref="-0.00275" damping="4"/>
      <!-- 60 g per unit of moving mass: keeps the carriage-on-wires mode at ~50 Hz,
           so the explicit wire-tension coupling is stable at 1 ms (README). -->
      <inertial pos="0 0 -0.02" mass="0.06" diaginertia="2e-5 2e-5 1e-5"/>
      <!-- The hook plate: the far end of every wire (site muscle_insertion on its upper
           face). Joint-less and massless: its mass is part of the load. -->
      <body name="hook" pos="0 0 0">
        <geom name="hook_geom" type="box" size="0.003 0.003 0.0015" pos="0 0 -0.0015" mass="0" contype="0" conaffinity="0" rgba="0.55 0.57 0.6 1"/>
        <site name="muscle_insertion" pos="0 0 0" size="0.0003" group="3"/>
      </body>
      <geom name="hook_coupling" type="cylinder" pos="0 0 -0.009" size="0.006 0.006" rgba="0.2 0.35 0.6 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="carriage_block" type="box" pos="0 0 -0.02" size="0.012 0.012 0.005" rgba="0.35 0.35 0.38 1" contype="0" conaffinity="0" mass="0"/>
    </body>
  </worldbody>

  <sensor>
    <jointpos name="load_position" joint="bias_slide"/>
  </sensor>
</mujoco>
