# Simulated opponents for `ttjax eval` / `ttjax isr2` (seed 000 H, I, Table 8).
# skill: seed 000 App. I groups players 3 and 5 as beginners, 4 and 2 as intermediate, 1 as
# advanced (from Table 8). miss_probability: the chance that the simulated human fails to
# return a ball the robot landed on its half. NOT in the seed (App. H only says "almost all
# [rallies] ended with the robot failing to return the ball"): chosen, small and ordered by skill.
skills:
  beginner: {miss_probability: 0.10}
  intermediate: {miss_probability: 0.05}
  advanced: {miss_probability: 0.02}
players:
  player1: {skill: advanced}
  player2: {skill: intermediate}
  player3: {skill: beginner}
  player4: {skill: intermediate}
  player5: {skill: beginner}
# Seed 000 Table 8: rally length over the 10 models each player evaluated (500 rallies each):
# min, 25th percentile, mean, std, 75th percentile, max. Used by App. J normalization against
# the real players ("table8" normalization in ttjax eval).
table8:
  player3: {min: 2, p25: 3.0, mean: 7.0, std: 5.9, p75: 9.0, max: 52}
  player5: {min: 2, p25: 3.8, mean: 10.4, std: 10.9, p75: 13.0, max: 85}
  player4: {min: 2, p25: 4.0, mean: 14.0, std: 16.1, p75: 18.0, max: 117}
  player2: {min: 2, p25: 4.0, mean: 16.8, std: 27.1, p75: 15.0, max: 190}
  player1: {min: 2, p25: 5.0, mean: 19.4, std: 27.6, p75: 22.0, max: 345}
