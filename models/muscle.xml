<!--
  The SMA muscle template: an anchor plate, a hook plate and ONE wire unit (unit_000).

  smamuscle.physics.mjcf.build_spec() copies every element named "unit_000_*" (and what it
  references) n_units times, lays the copies out on a square grid (wire_pitch_m) and
  sets the plate height to wire_length_m. Scenes place the two bodies with
  <attach model="muscle" body="plate"/> and <attach model="muscle" body="hook"/>.
  Units SI (m, kg, s, N). Parameters and their sources: models/README.md.

  Frame of the muscle: the hook's reference position is the origin, the plate is
  wire_length_m above it (+z); the wires run along z; tension pulls the hook up.

  Loaded on its own this file is a 1-wire isometric bench (both plates welded to world).
-->
<mujoco model="sma_muscle">
  <default>
    <!-- Named classes only: scenes merge these defaults into their own. -->
    <default class="sma_wire">
      <!-- Wire end points. Visual only. -->
      <site type="sphere" size="0.0003" rgba="0.85 0.85 0.9 1" group="3"/>
      <!-- width is the render radius (0.25 mm, 5x the real 0.05 mm so the bundle is
           visible); it has no physical effect on a tendon without wrapping geoms. -->
      <tendon width="0.00025" rgba="0.78 0.78 0.84 1"/>
      <!-- Wire tension actuator: force = ctrl, applied along the tendon with gear -1,
           so ctrl > 0 shortens the tendon (pulls the ends together). No ctrl limit:
           the plant writes the computed tension (>= 0) directly. -->
      <motor gear="-1" ctrllimited="false"/>
    </default>
    <default class="sma_hardware">
      <!-- Plates are rigid aluminium; no contacts are needed (scenes disable them). -->
      <geom type="box" density="2700" contype="0" conaffinity="0" rgba="0.55 0.57 0.6 1"/>
    </default>
  </default>

  <worldbody>
    <!-- Anchor plate (fixed). Its lower face (z = 0 of the body) carries the anchor
         sites; build_spec sets the body z to wire_length_m. -->
    <body name="plate" pos="0 0 0.1">
      <geom name="plate_geom" class="sma_hardware" size="0.003 0.003 0.0015" pos="0 0 0.0015"/>
      <site name="unit_000_anchor" class="sma_wire" pos="0 0 0"/>
    </body>

    <!-- Hook plate: the far end of every wire. Joint-less, massless (its mass is part
         of the load), so the load cell on it reads exactly the force the wires
         transmit. Scenes attach it to the load (isotonic, spring) or to the world
         (isometric). Its upper face (z = 0) carries the hook sites. -->
    <body name="hook" pos="0 0 0">
      <geom name="hook_geom" class="sma_hardware" size="0.003 0.003 0.0015" pos="0 0 -0.0015" mass="0"/>
      <site name="unit_000_hook" class="sma_wire" pos="0 0 0"/>
      <!-- z axis points from the plate to the hook (down the wires): the load cell's
           z component is the force the rig exerts on the hook along that axis, i.e.
           it is POSITIVE when the wires pull (reads sum of wire tensions). -->
      <site name="load_cell" type="box" size="0.001 0.001 0.001" zaxis="0 0 -1" rgba="0.9 0.3 0.2 1" group="3"/>
    </body>
  </worldbody>

  <tendon>
    <spatial name="unit_000_wire" class="sma_wire">
      <site site="unit_000_anchor"/>
      <site site="unit_000_hook"/>
    </spatial>
  </tendon>

  <actuator>
    <motor name="unit_000_act" class="sma_wire" tendon="unit_000_wire"/>
  </actuator>

  <sensor>
    <tendonpos name="unit_000_len" tendon="unit_000_wire"/>
    <actuatorfrc name="unit_000_frc" actuator="unit_000_act"/>
    <force name="load_cell" site="load_cell"/>
  </sensor>
</mujoco>
