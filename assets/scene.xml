<!--
  The ttjax scene: ITTF table (surface at world z = 0), net, floor, a visual ball, and the
  8-DOF robot behind the robot's end line (y < -1.37). World frame of REFERENCE.md: origin at
  the centre of the table surface, z up, +y toward the opponent, x across the table.
  Dimensions: ttjax/constants.py (ITTF Laws 2.1-2.3); placement: assets/README.md.
-->
<mujoco model="ttjax_scene">
  <include file="irb120t_gantry.xml"/>

  <!-- Timestep 1/300 s: 4 substeps per 75 Hz policy step (seed 000 D.1), finer than the
       arm's ~248 Hz EGM command period (4.03 ms); see assets/README.md "Timestep".
       No contacts exist, so the solver only sees joint-limit rows: 1 Newton iteration is
       enough; eulerdamp is off because no joint has damping (it only costs a factorisation). -->
  <option timestep="0.0033333333" integrator="Euler" solver="Newton" iterations="1"
          ls_iterations="4" cone="pyramidal">
    <flag eulerdamp="disable" contact="disable"/>
  </option>

  <statistic center="0 -0.8 0.1" extent="2.2"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-25"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="floor" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="5 5" reflectance="0.1"/>
    <material name="table_top" rgba="0.05 0.2 0.45 1"/>
    <material name="table_line" rgba="1 1 1 1"/>
    <material name="net" rgba="0.95 0.95 0.95 0.6"/>
    <material name="rail" rgba="0.55 0.57 0.6 1"/>
  </asset>

  <default>
    <default class="scene_visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" class="scene_visual" type="plane" size="0 0 0.05" pos="0 0 -0.76" material="floor"/>

    <!-- Table 2.74 x 1.525 m, 30 mm top whose surface is z = 0 (ITTF 2.1.1-2.1.2). -->
    <body name="table">
      <geom name="table_top" class="scene_visual" type="box" size="0.7625 1.37 0.015" pos="0 0 -0.015"
            material="table_top"/>
      <geom name="table_centre_line" class="scene_visual" type="box" size="0.0015 1.37 0.0005" pos="0 0 0.0005"
            material="table_line"/>
      <geom name="table_end_line_robot" class="scene_visual" type="box" size="0.7625 0.01 0.0005"
            pos="0 -1.36 0.0005" material="table_line"/>
      <geom name="table_end_line_opponent" class="scene_visual" type="box" size="0.7625 0.01 0.0005"
            pos="0 1.36 0.0005" material="table_line"/>
      <geom name="table_leg_1" class="scene_visual" type="box" size="0.03 0.03 0.3725" pos="0.65 1.2 -0.4025" rgba="0.2 0.2 0.2 1"/>
      <geom name="table_leg_2" class="scene_visual" type="box" size="0.03 0.03 0.3725" pos="-0.65 1.2 -0.4025" rgba="0.2 0.2 0.2 1"/>
      <geom name="table_leg_3" class="scene_visual" type="box" size="0.03 0.03 0.3725" pos="0.65 -1.2 -0.4025" rgba="0.2 0.2 0.2 1"/>
      <geom name="table_leg_4" class="scene_visual" type="box" size="0.03 0.03 0.3725" pos="-0.65 -1.2 -0.4025" rgba="0.2 0.2 0.2 1"/>
      <!-- Net 0.1525 m high; posts 0.1525 m outside the side lines (ITTF 2.2.2-2.2.3). -->
      <geom name="net" class="scene_visual" type="box" size="0.915 0.002 0.07625" pos="0 0 0.07625" material="net"/>
      <geom name="net_post_left" class="scene_visual" type="cylinder" size="0.01 0.07625" pos="-0.915 0 0.07625" rgba="0.1 0.1 0.1 1"/>
      <geom name="net_post_right" class="scene_visual" type="cylinder" size="0.01 0.07625" pos="0.915 0 0.07625" rgba="0.1 0.1 0.1 1"/>
    </body>

    <!-- Gantry rails (world-fixed; the carriages are in irb120t_gantry.xml). -->
    <body name="gantry_rails">
      <geom name="gantry_x_rail_front" class="scene_visual" type="box" size="1.25 0.03 0.03" pos="0 -1.45 -0.11" material="rail"/>
      <geom name="gantry_x_rail_back" class="scene_visual" type="box" size="1.25 0.03 0.03" pos="0 -2.05 -0.11" material="rail"/>
      <geom name="gantry_rail_post_1" class="scene_visual" type="box" size="0.03 0.03 0.305" pos="1.22 -1.45 -0.445" material="rail"/>
      <geom name="gantry_rail_post_2" class="scene_visual" type="box" size="0.03 0.03 0.305" pos="-1.22 -1.45 -0.445" material="rail"/>
      <geom name="gantry_rail_post_3" class="scene_visual" type="box" size="0.03 0.03 0.305" pos="1.22 -2.05 -0.445" material="rail"/>
      <geom name="gantry_rail_post_4" class="scene_visual" type="box" size="0.03 0.03 0.305" pos="-1.22 -2.05 -0.445" material="rail"/>
    </body>

    <!-- Visual ball: mocap, so it adds no DOF; envs write the analytic ball's position here. -->
    <body name="ball" mocap="true" pos="0 0.5 0.3">
      <geom name="ball" class="scene_visual" type="sphere" size="0.02" rgba="1 0.55 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
