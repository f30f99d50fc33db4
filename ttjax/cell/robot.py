"""The cell's robot: the MJCF robot on `mjx.step` with its own hidden actuator values (gains,
damping, joint friction, command-to-motion delay, speed and acceleration limits). No servo
surrogate and no kinematic chain: the paddle pose is the MJX data's site pose.

One `step` is one robot step of `dt_s` (1-2 ms): the command that reached the controller is
pushed into a per-joint delay line, read back at the joint's delay, slew-limited to the cell's
acceleration limit, clipped to its speed limit (the intvelocity actuators' ctrlrange) and
integrated by the actuators (position target = integral of the command) in one `mjx.step`.
The paddle pose `mjx.step` leaves in the data is that of the qpos it started from (MuJoCo runs
kinematics before integrating), so `step` returns the pose at the start of the step; the env
steps the ball over the robot step that just ended.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from ttjax import latency, robot
from ttjax.robot.model import mjx_module


@struct.dataclass
class CellRobotState:
    mjx_data: Any              # mjx.Data of the robot
    cmd_held: jax.Array        # (8,) the command the controller took at its last control tick
    delay_line: jax.Array      # (L, 8) robot-rate history of the held command, newest first
    qd_target: jax.Array       # (8,) the last command after the controller's own limits (slew state)


class CellRobot:
    """Build once per cell (host side): the hidden values go into the mjModel."""

    def __init__(self, hidden: dict, dt_s: float, limits=None, tick_steps: int = 1):
        import mujoco

        self.dt_s = float(dt_s)
        self.tick_steps = int(tick_steps)
        self.limits = limits if limits is not None else robot.default_limits()
        mj = robot.load_mjmodel()
        mj.opt.timestep = self.dt_s
        kp = mj.actuator_gainprm[:, 0].copy()
        kv = -mj.actuator_biasprm[:, 2].copy()
        dof = mj.actuator_trnid[:, 0]     # actuator i drives joint dof[i] (one dof per joint here)
        mj.actuator_gainprm[:, 0] = kp * hidden["kp_scale"]
        mj.actuator_biasprm[:, 1] = -kp * hidden["kp_scale"]
        mj.actuator_biasprm[:, 2] = -kv * hidden["kv_scale"]
        mj.dof_damping[dof] = hidden["damping_frac_kv"] * kv
        mj.dof_frictionloss[dof] = hidden["frictionloss"]
        qd_max = np.asarray(self.limits.qd_max, np.float64)
        self.qd_limit = jnp.asarray(hidden["qd_limit_frac"] * qd_max, jnp.float32)
        self.qdd_limit = jnp.asarray(hidden["qdd_limit_frac"] * np.asarray(self.limits.qdd_max), jnp.float32)
        mj.actuator_ctrlrange[:, 0] = -np.asarray(self.qd_limit)
        mj.actuator_ctrlrange[:, 1] = np.asarray(self.qd_limit)
        mj.actuator_ctrllimited[:] = 1
        self.mjmodel = mj
        self.mjx_model = robot.load_mjx(mj)
        self.delay_steps = jnp.asarray(np.asarray(hidden["delay_ms"]) * 1e-3 / self.dt_s, jnp.float32)
        self.delay_rows = latency.line_length(float(np.max(hidden["delay_ms"])) * 1e-3, self.dt_s)
        self.site_id = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, "paddle")
        self.q_home = jnp.asarray(robot.home_q(), jnp.float32)
        # The home pose's paddle by plain MuJoCo, once: an episode starts there at rest.
        d = mujoco.MjData(mj)
        d.qpos[:] = np.asarray(self.q_home)
        mujoco.mj_forward(mj, d)
        self.home_paddle_pos = np.asarray(d.site_xpos[self.site_id], np.float32)
        self.home_paddle_rot = np.asarray(d.site_xmat[self.site_id].reshape(3, 3), np.float32)
        self._home_data = jax.jit(robot.make_dynamics_data)(self.mjx_model, self.q_home)

    def init(self) -> CellRobotState:
        """At rest at home, holding position (the actuators' integrated targets at home)."""
        z = jnp.zeros(robot.N_JOINTS, jnp.float32)
        return CellRobotState(mjx_data=self._home_data, cmd_held=z,
                              delay_line=latency.init_line(self.delay_rows, z), qd_target=z)

    def step(self, st: CellRobotState, cmd_at_controller, robot_step_index):
        """One robot step -> (state, paddle pos (3,), rot (3, 3) at the step's start, diverged).

        The controller takes the incoming command at its control ticks (every `tick_steps` robot
        steps, robot step index 0 being a tick) and holds it between them (EGM); `st.cmd_held` is
        what it took, the joint log's cmd."""
        mjx = mjx_module()

        tick = (robot_step_index % self.tick_steps) == 0
        held = jnp.where(tick, cmd_at_controller, st.cmd_held)
        line = latency.push(st.delay_line, held)
        cmd = latency.read(line, self.delay_steps)
        max_change = self.qdd_limit * self.dt_s
        target = jnp.clip(st.qd_target + jnp.clip(cmd - st.qd_target, -max_change, max_change),
                          -self.qd_limit, self.qd_limit)
        d = st.mjx_data.replace(ctrl=target.astype(st.mjx_data.ctrl.dtype))
        d = mjx.step(self.mjx_model, d)
        pos = d.site_xpos[self.site_id]
        rot = d.site_xmat[self.site_id].reshape(3, 3)
        return (CellRobotState(mjx_data=d, cmd_held=held, delay_line=line, qd_target=target), pos, rot,
                robot.physics_diverged(d))

    def drive(self, cmds):
        """(q, qd) (E, T, 8) float64 numpy at each control tick of the robot driven from rest at home by
        the joint-velocity commands `cmds` (E, T, 8), one per control tick (the controller holds each for
        `tick_steps` robot steps); q, qd are measured at the tick, before its command acts. One jit, vmapped
        over the episodes (a lab's identification run: ttjax.cell.reality.CellReality.record_excitation)."""

        @jax.jit
        def run(cmds):
            def one(seq):
                def tick(carry, c):
                    st, k = carry
                    q, qd = self.q(st), self.qd(st)

                    def sub(cc, _):
                        s, kk = cc
                        s, _, _, _ = self.step(s, c, kk)
                        return (s, kk + 1), None
                    (st, k), _ = jax.lax.scan(sub, (st, k), None, length=self.tick_steps)
                    return (st, k), (q, qd)
                return jax.lax.scan(tick, (self.init(), jnp.zeros((), jnp.int32)), seq)[1]
            return jax.vmap(one)(cmds)

        q, qd = run(jnp.asarray(cmds, jnp.float32))
        return np.asarray(q, np.float64), np.asarray(qd, np.float64)

    @staticmethod
    def q(st: CellRobotState):
        return st.mjx_data.qpos

    @staticmethod
    def qd(st: CellRobotState):
        return st.mjx_data.qvel
