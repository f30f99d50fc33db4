"""ttjax: JAX/MJX training framework for a table-tennis robot.

ABB IRB 120T on a two-axis Festo gantry (8 DOF); the i-Sim2Real rally task
and the Gao/Tebbe/Zell stroke task; BGS/ARS and the TD3 family as learners.
"""

__version__ = "0.1.0"
