"""World constants: the ITTF table, net and ball, in the project's world frame.

Origin at the centre of the table surface, z up, +y toward the opponent end,
robot end at y < 0, x across the table (REFERENCE.md, "World frame").
Sources: ITTF Handbook, Laws 2.1-2.3 (table, net, ball).
"""

TABLE_LENGTH_M = 2.74          # ITTF 2.1.1
TABLE_WIDTH_M = 1.525          # ITTF 2.1.1
TABLE_HEIGHT_M = 0.76          # ITTF 2.1.2: playing surface above the floor
TABLE_HALF_LENGTH_M = TABLE_LENGTH_M / 2
TABLE_HALF_WIDTH_M = TABLE_WIDTH_M / 2
FLOOR_Z_M = -TABLE_HEIGHT_M    # floor plane in the world frame
NET_HEIGHT_M = 0.1525          # ITTF 2.2.3
NET_OVERHANG_M = 0.1525        # ITTF 2.2.2: net posts 15.25 cm outside the side lines
NET_HALF_SPAN_M = TABLE_HALF_WIDTH_M + NET_OVERHANG_M
BALL_RADIUS_M = 0.020          # ITTF 2.3.1: 40 mm diameter
BALL_MASS_KG = 0.0027          # ITTF 2.3.2: 2.7 g
GRAVITY_MPS2 = 9.81
AIR_DENSITY_KGPM3 = 1.29       # seed 000 C.4
ITTF_RESTITUTION = 0.876       # ITTF 2.1.3: ~23 cm rebound from 30 cm: sqrt(23/30)
