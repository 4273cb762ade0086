<!-- The task scene of the seed paper's Fig. 1: push the obstacle aside, pick the bag from table A
     with both palms, place it on the white table B. World frame: the robot stands at the origin
     facing +x, +y to its left, z up (floor at z = 0).

     This file holds the environment only. rt-sim composes it with the robot MJCF that the
     pipeline's robot file names (holosoma's G1 in its plane scene: floor, light, robot): it writes
     a wrapper MJCF under build/scenes/ that <include>s the robot MJCF, then this file, so the
     robot's joints, actuators and qpos come first and this file's free bodies follow. The floor is
     the robot scene's `floor` plane. See README.md for the numbers and the randomization. -->
<mujoco model="task-g1">
  <default>
    <default class="table">
      <geom type="box" contype="1" conaffinity="1" friction="1.0 0.005 0.0001"/>
    </default>
  </default>

  <asset>
    <material name="table_a_wood" rgba="0.55 0.38 0.22 1"/>
    <material name="table_b_white" rgba="0.95 0.95 0.95 1"/>
    <material name="bag_red" rgba="0.80 0.22 0.12 1"/>
    <material name="obstacle_green" rgba="0.20 0.60 0.30 1"/>
  </asset>

  <worldbody>
    <!-- Table A: 0.50 m deep (x) × 1.10 m wide (y), top surface at z = 0.78 m, front edge at
         x = 0.24 m. Static body; its origin is the centre of the top slab (its first geom). -->
    <body name="table_a" pos="0.49 0 0.76">
      <geom name="table_a_top" class="table" size="0.25 0.55 0.02" material="table_a_wood"/>
      <geom name="table_a_leg1" class="table" pos=" 0.22  0.52 -0.39" size="0.02 0.02 0.37" material="table_a_wood"/>
      <geom name="table_a_leg2" class="table" pos=" 0.22 -0.52 -0.39" size="0.02 0.02 0.37" material="table_a_wood"/>
      <geom name="table_a_leg3" class="table" pos="-0.22  0.52 -0.39" size="0.02 0.02 0.37" material="table_a_wood"/>
      <geom name="table_a_leg4" class="table" pos="-0.22 -0.52 -0.39" size="0.02 0.02 0.37" material="table_a_wood"/>
    </body>

    <!-- Table B (white), behind the robot's left, turned 45° to face it (the robot turns left 135°
         in place with the bag to face it): 0.60 m wide (local x) × 0.50 m deep (local y), top at
         z = 0.78 m. Its near edge is 0.25 m from its centre along local −y, i.e. toward the start
         pose. Static body; origin = centre of the top slab; yaw 45° (quat about z). -->
    <body name="table_b" pos="-0.19 0.64 0.76" quat="0.92388 0 0 0.38268">
      <geom name="table_b_top" class="table" size="0.30 0.25 0.02" material="table_b_white"/>
      <geom name="table_b_leg1" class="table" pos=" 0.27  0.22 -0.39" size="0.02 0.02 0.37" material="table_b_white"/>
      <geom name="table_b_leg2" class="table" pos=" 0.27 -0.22 -0.39" size="0.02 0.02 0.37" material="table_b_white"/>
      <geom name="table_b_leg3" class="table" pos="-0.27  0.22 -0.39" size="0.02 0.02 0.37" material="table_b_white"/>
      <geom name="table_b_leg4" class="table" pos="-0.27 -0.22 -0.39" size="0.02 0.02 0.37" material="table_b_white"/>
    </body>

    <!-- The bag: a rigid box, 0.12 m deep × 0.22 m wide (between the palms) × 0.14 m tall,
         1.0 kg, high friction (1.2, torsional 0.02: condim 4) so two palms can squeeze and lift
         it. Resting on table A (centre z = 0.78 + 0.07). -->
    <body name="bag" pos="0.52 0 0.85">
      <freejoint name="bag_free"/>
      <geom name="bag_box" type="box" size="0.06 0.11 0.07" mass="1.0" condim="4"
            friction="1.2 0.02 0.0001" priority="1" solimp="0.95 0.99 0.001" solref="0.01 1" contype="1" conaffinity="1" material="bag_red"/>
    </body>

    <!-- The obstacle: a lighter box (0.3 kg, friction 0.5) between the robot and the bag, near
         table A's front edge: it must be pushed aside before the bag can be reached. -->
    <body name="obstacle" pos="0.34 0 0.84">
      <freejoint name="obstacle_free"/>
      <geom name="obstacle_box" type="box" size="0.04 0.06 0.06" mass="0.3"
            friction="0.4 0.005 0.0001" priority="1" contype="1" conaffinity="1" material="obstacle_green"/>
    </body>
  </worldbody>
</mujoco>
