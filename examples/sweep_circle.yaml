# Whether the follower walks the issue's 2 m circle, and stands after it, at paces about its
# 0.15 m/s: nine speeds 0.01 m/s apart, each circle followed by 19 s at rest (the leader's
# hold_end; a robot that steps in place after the circle fell 14 s after it at 0.15 m/s before
# the stance ankles damped its tilt). The table's `status` says which fell and when: none since
# that damping (`walk.tilt_rate_gain`; 4 of 9 before). 9 trials, about 950 simulated seconds.
#
#   cocarry sweep examples/sweep_circle.yaml            # into sweep-circle/, on every core
name: circle
search: grid
seed: 0
fixed:
  mode: follower
  profile: circle
  lead.hold_end: 19.0     # [s] still after the circle
params:
  lead.speed: [0.11, 0.12, 0.13, 0.14, 0.15, 0.16, 0.17, 0.18, 0.19]   # [m/s]
objective: leader_peak_N
