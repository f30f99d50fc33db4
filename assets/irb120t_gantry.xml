<!--
  ABB IRB 120T on a 2-axis Festo gantry with a table-tennis paddle: 8 DOF
  (gantry_x, gantry_y, j1..j6). Every number's source: assets/README.md. This file is the one
  home of the joint ranges, the speed limits (the actuators' ctrlrange), masses, link offsets,
  placement and the paddle's geometry (ttjax.robot.limits reads them from it); what MJCF cannot
  hold (acceleration limits, the safety layer's table clearance) is in ttjax/data/robot_limits.yaml.
  Link offsets, axes, ranges and inertials: ROS-Industrial abb_irb120_support
  urdf/irb120t_3_58_macro.xacro (Apache-2.0). Geometry is primitive and visual only:
  the ball is analytic (REFERENCE.md "Why the ball is not an MJX contact body"), so no
  geom collides with anything and MJX evaluates no contact pairs.
-->
<mujoco model="irb120t_gantry">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <!-- Visual-only geometry: no contact pairs for MJX to evaluate. -->
    <geom contype="0" conaffinity="0" group="2" density="0"/>
    <default class="gantry">
      <joint type="slide" damping="0" armature="0"/>
      <!-- Integrated-velocity servo: the policy's joint-velocity command is integrated into
           a position target (clamped to the joint range by inheritrange) that a PD loop
           tracks, the way EGM/Festo are commanded (position targets + speed, seed 000 D.1). -->
      <intvelocity inheritrange="1"/>
      <default class="gantry_visual">
        <geom type="box" rgba="0.55 0.57 0.6 1"/>
      </default>
    </default>
    <default class="irb120">
      <joint type="hinge" damping="0"/>
      <default class="axis_main">
        <joint armature="0.05"/>
        <intvelocity inheritrange="1"/>
      </default>
      <default class="axis_wrist">
        <joint armature="0.01"/>
        <intvelocity inheritrange="1"/>
      </default>
      <default class="link_visual">
        <geom type="capsule" rgba="0.94 0.45 0.1 1"/>
      </default>
    </default>
    <default class="paddle">
      <default class="paddle_visual">
        <geom rgba="0.75 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- gantry_x = 0 puts the arm base at (0, -1.75, 0) (assets/README.md "Placement"); the
         rails are world-fixed, so their visuals belong to the scene (scene.xml). -->
    <body name="gantry_x_carriage" pos="0 -1.75 0">
      <inertial pos="0 0 0" mass="8.0" diaginertia="0.3 0.3 0.3"/>
      <joint name="gantry_x" class="gantry" axis="1 0 0" range="-1.0 1.0"/>
      <geom name="gantry_x_carriage" class="gantry_visual" size="0.12 0.35 0.02" pos="0 0 -0.06"/>
      <body name="gantry_y_carriage">
        <inertial pos="0 0 0" mass="4.0" diaginertia="0.05 0.05 0.05"/>
        <joint name="gantry_y" class="gantry" axis="0 1 0" range="-0.25 0.25"/>
        <geom name="gantry_y_carriage" class="gantry_visual" size="0.11 0.11 0.02" pos="0 0 -0.02"
              rgba="0.35 0.37 0.4 1"/>
        <!-- The IRB 120 base frame is turned +90 deg about z so its x axis (the arm's
             forward direction at j1 = 0) points along world +y, toward the table. -->
        <body name="base_link" gravcomp="1" pos="0 0 0" quat="0.70710678 0 0 0.70710678">
          <inertial pos="-0.04204 8.01e-05 0.07964" mass="6.215"
                    fullinertia="0.0247272 0.0491285 0.0472376 -8.0784e-05 0.00130902 -8.0419e-06"/>
          <geom name="base_link" class="link_visual" type="cylinder" size="0.09 0.08" pos="0 0 0.08"/>
          <body name="link_1" gravcomp="1" pos="0 0 0">
            <inertial pos="9.77e-05 -0.00012 0.23841" mass="3.067"
                      fullinertia="0.0142175 0.0144041 0.0104533 -1.28579e-05 -2.31364e-05 1.93404e-05"/>
            <joint name="j1" class="axis_main" axis="0 0 1" range="-2.87979327 2.87979327"/>
            <geom name="link_1" class="link_visual" size="0.07" fromto="0 0 0.17 0 0 0.29"/>
            <body name="link_2" gravcomp="1" pos="0 0 0.290">
              <inertial pos="0.00078 -0.00212 0.10124" mass="3.909"
                        fullinertia="0.0603111 0.041569 0.0259548 9.83431e-06 5.72407e-05 -0.00050497"/>
              <joint name="j2" class="axis_main" axis="0 1 0" range="-1.91986218 1.91986218"/>
              <geom name="link_2" class="link_visual" size="0.055" fromto="0 0 0 0 0 0.27"/>
              <body name="link_3" gravcomp="1" pos="0 0 0.270">
                <inertial pos="0.02281 0.00106 0.05791" mass="2.944"
                          fullinertia="0.00835606 0.016713 0.0126984 -8.01545e-05 0.00142884 -0.000182227"/>
                <joint name="j3" class="axis_main" axis="0 1 0" range="-1.91986218 1.22173048"/>
                <geom name="link_3" class="link_visual" size="0.05" fromto="0 0 0 0 0 0.07"/>
                <body name="link_4" gravcomp="1" pos="0 0 0.070">
                  <inertial pos="0.2247 0.00015 0.00041" mass="1.328"
                            fullinertia="0.00284661 0.00401346 0.0052535 -2.12765e-05 -1.6435e-05 1.31336e-05"/>
                  <joint name="j4" class="axis_wrist" axis="1 0 0" range="-2.7925268 2.7925268"/>
                  <geom name="link_4" class="link_visual" size="0.04" fromto="0 0 0 0.302 0 0"/>
                  <body name="link_5" gravcomp="1" pos="0.302 0 0">
                    <inertial pos="-0.00109 3.68e-05 6.22e-05" mass="0.546"
                              fullinertia="0.000404891 0.000892825 0.000815468 1.61943e-06 8.46805e-07 -1.51792e-08"/>
                    <joint name="j5" class="axis_wrist" axis="0 1 0" range="-2.0943951 2.0943951"/>
                    <geom name="link_5" class="link_visual" size="0.03" fromto="0 0 0 0.072 0 0"/>
                    <body name="link_6" gravcomp="1" pos="0.072 0 0">
                      <inertial pos="-0.00706 -0.00017 -1.32e-06" mass="0.137" diaginertia="0.001 0.001 0.001"/>
                      <joint name="j6" class="axis_wrist" axis="1 0 0" range="-6.98131701 6.98131701"/>
                      <geom name="link_6" class="link_visual" type="cylinder" size="0.03 0.005" pos="0.005 0 0"
                            zaxis="1 0 0" rgba="0.1 0.1 0.1 1"/>
                      <!-- ROS-Industrial "flange" frame (= link_6 frame; x along the tool axis). -->
                      <site name="flange" pos="0 0 0" size="0.01" group="3"/>
                      <!-- Paddle: 174.3 mm extension along the flange x axis (seed 000 D.1), then a
                           158 x 150 x 10 mm blade whose plane holds the extension; the blade centre
                           is half a blade length (0.079) past the extension's end. -->
                      <body name="paddle" gravcomp="1" pos="0.2533 0 0">
                        <inertial pos="-0.05 0 0" mass="0.17" diaginertia="0.0003 0.0010 0.0012"/>
                        <geom name="paddle_extension" class="paddle_visual" type="capsule" size="0.008"
                              fromto="-0.2533 0 0 -0.079 0 0" rgba="0.7 0.7 0.7 1"/>
                        <geom name="paddle_blade" class="paddle_visual" type="ellipsoid" size="0.079 0.075 0.005"/>
                        <!-- Paddle centre; its z axis is the face normal (the ball model's rot[:, 2]). -->
                        <site name="paddle" pos="0 0 0" size="0.01" group="3"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- ctrlrange = the joint speed limits (their one home; assets/README.md), in m/s and rad/s.
         kp = I w^2, kv = 2 I w: critically damped at w = 60 rad/s for the joint-space inertia
         diagonal I at the zero pose (README "Actuation"). -->
    <intvelocity name="gantry_x" class="gantry" joint="gantry_x" kp="109000" kv="3640" ctrlrange="-2.0 2.0"/>
    <intvelocity name="gantry_y" class="gantry" joint="gantry_y" kp="80300" kv="2680" ctrlrange="-2.0 2.0"/>
    <intvelocity name="j1" class="axis_main" joint="j1" kp="1080" kv="36" ctrlrange="-4.36332313 4.36332313"/>
    <intvelocity name="j2" class="axis_main" joint="j2" kp="3300" kv="110" ctrlrange="-4.36332313 4.36332313"/>
    <intvelocity name="j3" class="axis_main" joint="j3" kp="1040" kv="35" ctrlrange="-4.36332313 4.36332313"/>
    <intvelocity name="j4" class="axis_wrist" joint="j4" kp="53" kv="1.75" ctrlrange="-7.33038286 7.33038286"/>
    <intvelocity name="j5" class="axis_wrist" joint="j5" kp="95" kv="3.2" ctrlrange="-10.29744259 10.29744259"/>
    <intvelocity name="j6" class="axis_wrist" joint="j6" kp="41" kv="1.36" ctrlrange="-10.47197551 10.47197551"/>
  </actuator>
</mujoco>
