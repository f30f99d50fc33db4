# Limits and dimensions of the 8-DOF robot (Festo 2-axis gantry + ABB IRB 120T + paddle).
# The ONE place these numbers live: ttjax.robot reads this file, assets/irb120t_gantry.xml
# must agree with it, and tests/robot/test_mjcf.py checks that it does.
# "chosen" = not published anywhere we could find; a plausible value made a parameter.
# IRB 120T numbers: REFERENCE.md "Robot", from ROS-Industrial abb_irb120_support
# urdf/irb120t_3_58_macro.xacro (Apache-2.0) and the ABB IRB 120T product spec.

joints:
  # Festo gantry: stroke, speed and acceleration are not published (REFERENCE.md "Robot",
  # last item; seed 000 D.1 only says "position targets at a fixed velocity, up to 125 Hz").
  - {name: gantry_x, type: slide, range_m: [-1.0, 1.0], speed_max_mps: 2.0, accel_max_mps2: 10.0,
     source: "chosen: ~2 m stroke across the table width, 2 m/s (REFERENCE.md); 10 m/s^2 chosen"}
  - {name: gantry_y, type: slide, range_m: [-0.25, 0.25], speed_max_mps: 2.0, accel_max_mps2: 10.0,
     source: "chosen: 0.5 m stroke along the table, 2 m/s (REFERENCE.md); 10 m/s^2 chosen"}
  # IRB 120T: ranges = xacro <limit lower/upper>, speeds = xacro <limit velocity> = IRB 120T spec.
  # No torque or acceleration limits are published: accelerations are chosen (full speed in
  # ~0.17 s for the main axes, ~0.2 s for the wrist).
  - {name: j1, type: hinge, range_deg: [-165, 165], speed_max_degps: 250, accel_max_degps2: 1500,
     source: "xacro joint_1; accel chosen"}
  - {name: j2, type: hinge, range_deg: [-110, 110], speed_max_degps: 250, accel_max_degps2: 1500,
     source: "xacro joint_2; accel chosen"}
  - {name: j3, type: hinge, range_deg: [-110, 70], speed_max_degps: 250, accel_max_degps2: 1500,
     source: "xacro joint_3; accel chosen"}
  - {name: j4, type: hinge, range_deg: [-160, 160], speed_max_degps: 420, accel_max_degps2: 2500,
     source: "xacro joint_4 (IRB 120T); accel chosen"}
  - {name: j5, type: hinge, range_deg: [-120, 120], speed_max_degps: 590, accel_max_degps2: 3000,
     source: "xacro joint_5 (IRB 120T); accel chosen"}
  - {name: j6, type: hinge, range_deg: [-400, 400], speed_max_degps: 600, accel_max_degps2: 3000,
     source: "xacro joint_6 (IRB 120T); accel chosen"}

# Link masses (kg): xacro <inertial><mass> (REFERENCE.md "URDF masses"); carriages chosen.
masses_kg:
  gantry_x_carriage: 8.0    # chosen: Festo EGC-class belt axis slide + cross beam
  gantry_y_carriage: 4.0    # chosen
  base_link: 6.215
  link_1: 3.067
  link_2: 3.909
  link_3: 2.944
  link_4: 1.328
  link_5: 0.546
  link_6: 0.137
  paddle: 0.17              # chosen: blade with rubbers (~0.12) + aluminium extension (~0.05)

# IRB 120 link offsets (m), joint origin in the parent link frame (xacro <origin xyz>).
link_offsets_m:
  j1: [0.0, 0.0, 0.0]
  j2: [0.0, 0.0, 0.290]
  j3: [0.0, 0.0, 0.270]
  j4: [0.0, 0.0, 0.070]
  j5: [0.302, 0.0, 0.0]
  j6: [0.072, 0.0, 0.0]

# Where the robot stands in the world frame (chosen, see assets/README.md "Placement").
placement:
  rail_y_m: -1.75        # arm base y at gantry_y = 0 (base y spans -2.0 .. -1.5; end line -1.37)
  rail_x_m: 0.0          # arm base x at gantry_x = 0 (table centre line)
  base_z_m: 0.0          # IRB 120 base plate at the table-surface height

# Paddle (seed 000 D.1: "standard paddle with the handle removed attached to a 174.3mm
# extension"). Blade: ITTF does not fix its size; 158 x 150 mm is a common blade.
paddle:
  extension_m: 0.1743    # seed 000 D.1: flange to the blade's neck, along the flange x axis
  blade_length_m: 0.158  # along the extension (chosen: common blade)
  blade_width_m: 0.150   # chosen: common blade
  thickness_m: 0.010     # chosen: ~6 mm ply + two 2 mm rubbers
  table_clearance_m: 0.02  # safety layer (chosen): lowest blade point kept this far above the surface
  table_brake_mps2: 20.0   # safety layer (chosen): deceleration of the blade's descent near the table

# Physics step of the servo fit (ttjax/robot/fit_servo.py; assets/README.md "Timestep"): MJX at 1/300 s,
# 4 substeps per 75 Hz policy step. The rally env runs its own `env.substeps` (default 3, 4.44 ms: envs/rally.py).
policy_rate_hz: 75       # seed 000 D.1
substeps_per_policy_step: 4

# Forehand-ready home pose (seed 000 D.1 names a "forehand-pose" home but gives no angles):
# chosen by IK with the gantry centred: paddle centre at (0.30, -1.45, 0.30) m, right of the
# arm (+x), face normal toward the opponent (+y), blade hanging down-right.
home_pose:
  gantry_x_m: 0.0
  gantry_y_m: 0.0
  j1_deg: -16
  j2_deg: 0
  j3_deg: 15
  j4_deg: -43
  j5_deg: 68
  j6_deg: 0
