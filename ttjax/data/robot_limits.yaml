# The robot's numbers that MJCF cannot hold (Festo 2-axis gantry + ABB IRB 120T + paddle).
# Joint ranges, speed limits (the actuators' ctrlrange), masses, link offsets, placement and the
# paddle's geometry live in assets/irb120t_gantry.xml, their sources in assets/README.md;
# ttjax.robot.limits reads both files, and nothing is copied from one into the other.
# "chosen" = not published anywhere we could find; a plausible value made a parameter.

joints:
  # Festo gantry: acceleration is not published (REFERENCE.md "Robot", last item; seed 000 D.1
  # only says "position targets at a fixed velocity, up to 125 Hz").
  - {name: gantry_x, accel_max_mps2: 10.0, source: "chosen"}
  - {name: gantry_y, accel_max_mps2: 10.0, source: "chosen"}
  # IRB 120T: no torque or acceleration limits are published: accelerations are chosen (full
  # speed in ~0.17 s for the main axes, ~0.2 s for the wrist).
  - {name: j1, accel_max_degps2: 1500, source: "chosen"}
  - {name: j2, accel_max_degps2: 1500, source: "chosen"}
  - {name: j3, accel_max_degps2: 1500, source: "chosen"}
  - {name: j4, accel_max_degps2: 2500, source: "chosen"}
  - {name: j5, accel_max_degps2: 3000, source: "chosen"}
  - {name: j6, accel_max_degps2: 3000, source: "chosen"}

# The safety layer's paddle-off-the-table rule (ttjax.robot.safety; the blade itself is the MJCF's).
paddle:
  table_clearance_m: 0.02  # chosen: lowest blade point kept this far above the surface
  table_brake_mps2: 20.0   # chosen: deceleration of the blade's descent near the table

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
