"""The 8-DOF table-tennis robot (Festo gantry + ABB IRB 120T + paddle) for MJX envs:
model loading, paddle kinematics, the servo and dynamics modes, the safety layer and IK.
"""

from ttjax.robot.ik import IKResult, ik, ik_multistart
from ttjax.robot.limits import (JOINT_NAMES, N_JOINTS, KinematicChain, RobotLimits, chain_from_mjmodel,
                                default_limits, read_limits_file)
from ttjax.robot.model import (CHAIN_PRODUCTS, chain_flange_pose, chain_paddle_pose, chain_paddle_velocity, flange_pose,
                               home_q, load_mjmodel, load_mjx, paddle_lowest_z, paddle_pose, paddle_velocity,
                               resolve_products, scene_path, site_poses)
from ttjax.robot.safety import TABLE_SCALE_ITERS, braking_speed, safety_layer, safety_layer_with_scale
from ttjax.robot.servo import (ServoParams, dynamics_step, load_servo_params, make_dynamics_data,
                               physics_diverged, servo_step)

__all__ = [
    "JOINT_NAMES", "N_JOINTS", "KinematicChain", "RobotLimits", "default_limits", "read_limits_file",
    "chain_from_mjmodel", "scene_path", "load_mjmodel", "load_mjx", "paddle_pose", "paddle_velocity",
    "flange_pose", "site_poses", "chain_paddle_pose", "chain_paddle_velocity", "chain_flange_pose",
    "paddle_lowest_z", "home_q", "CHAIN_PRODUCTS", "resolve_products",
    "ServoParams", "load_servo_params", "servo_step", "dynamics_step", "make_dynamics_data",
    "physics_diverged", "safety_layer", "safety_layer_with_scale", "braking_speed", "TABLE_SCALE_ITERS",
    "ik", "ik_multistart", "IKResult",
]
