"""The stroke env's `robot` racket mode: the 8-DOF robot (Festo gantry + IRB 120T) must take the
commanded hitting pose and velocity; the impact uses the paddle as MJX kinematics puts it.

`execute(paddle)`: IK (ttjax.robot.ik_multistart, damped least squares inside the joint
position limits) to the commanded blade centre and face normal (either face), then the joint
velocities that give the commanded linear paddle velocity with no paddle rotation (damped
pseudo-inverse of the 6 x 8 paddle Jacobian). The stroke is infeasible if the IK misses the
pose or a joint would exceed its speed limit (RobotLimits.qd_max); otherwise the returned
Paddle is the robot's own at that q, qd: pose and velocity by the plain-array chain
(`ttjax.robot.chain_paddle_pose` / `chain_paddle_velocity`, equal to MJX kinematics within
1e-5, tests/robot/test_mjcf.py) or, with `kinematics="mjx"`, by `mjx.kinematics`
(`ttjax.robot.paddle_pose` / `paddle_velocity`). On the CPU the MJX pair cost 12.7 s + 97.7 s
per 1000 strokes (jit + vmap, 2 shared cores) against ~4 s for one IK solve: the chain is
the default. Not modelled: the approach
motion before contact (whether the arm gets there in time under its acceleration limits).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax import ball
from ttjax import robot


class RobotRacket:
    """Executes commanded racket states on the robot model; pure JAX, vmappable."""

    def __init__(self, limits: robot.RobotLimits | None = None, ik_iters: int = 80,
                 velocity_damping: float = 1e-3, kinematics: str = "chain"):
        if kinematics not in ("chain", "mjx"):
            raise ValueError(f"kinematics must be 'chain' or 'mjx', got {kinematics!r}")
        self.limits = limits or robot.default_limits()
        self.kinematics = kinematics
        self.mjx_model = robot.load_mjx() if kinematics == "mjx" else None
        self.ik_iters = ik_iters
        self.velocity_damping = velocity_damping

    def _starts(self, target):
        """Forehand home with the gantry under the target and its backhand mirror."""
        lim, home = self.limits, robot.home_q()
        fore = home.at[0].set(jnp.clip(target[0] - 0.3, lim.q_min[0], lim.q_max[0]))
        back = home.at[0].set(jnp.clip(target[0] + 0.3, lim.q_min[0], lim.q_max[0])).at[2].set(-home[2])
        return jnp.stack([fore, back])

    def joint_velocity(self, q, paddle_vel):
        """qd (8,) with paddle linear velocity `paddle_vel` and zero angular velocity."""
        chain = self.limits.chain

        def twist(qd):
            v, w = robot.chain_paddle_velocity(chain, q, qd)
            return jnp.concatenate([v, w])

        jac = jax.jacfwd(twist)(jnp.zeros(8, jnp.float32))          # (6, 8), linear in qd
        want = jnp.concatenate([paddle_vel, jnp.zeros(3, jnp.float32)])
        gram = jac @ jac.T + self.velocity_damping * jnp.eye(6)
        return jac.T @ jnp.linalg.solve(gram, want)

    def execute(self, paddle: ball.Paddle):
        """(the robot's Paddle at contact, infeasible flag) for a commanded Paddle."""
        target, normal = paddle.pos, paddle.rot[:, 2]
        starts = self._starts(target)
        front = robot.ik_multistart(self.limits, target, normal, starts, n_iters=self.ik_iters)
        back = robot.ik_multistart(self.limits, target, -normal, starts, n_iters=self.ik_iters)
        use_front = front.success & (~back.success | (front.pos_err_m <= back.pos_err_m))
        res = jax.tree.map(lambda a, b: jnp.where(use_front, a, b), front, back)
        qd = self.joint_velocity(res.q, paddle.vel)
        too_fast = jnp.any(jnp.abs(qd) > self.limits.qd_max)
        if self.kinematics == "mjx":
            pos, rot = robot.paddle_pose(self.mjx_model, res.q)
            vel, ang_vel = robot.paddle_velocity(self.mjx_model, res.q, qd)
        else:
            pos, rot = robot.chain_paddle_pose(self.limits.chain, res.q)
            vel, ang_vel = robot.chain_paddle_velocity(self.limits.chain, res.q, qd)
        executed = paddle.replace(pos=pos, rot=rot, vel=vel, ang_vel=ang_vel)
        return executed, ~res.success | too_fast
