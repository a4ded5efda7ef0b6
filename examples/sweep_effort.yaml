# What the proactive follower costs the leader, against the passive one, over the scripted
# leaders and three human-arm stiffnesses: the FSM's primitive duration T is tuned; each task and
# arm also runs once, first, under the passive follower (x_0 = x, the same walker), the baseline
# of `effort_ratio_to_passive`. 36 trials, about 430 simulated seconds.
#
#   cocarry sweep examples/sweep_effort.yaml            # into sweep-effort/, on every core
#   cocarry sweep examples/sweep_effort.yaml --limit 4  # a taste; the same command goes on
#   cocarry sweep --replay 3 --out sweep-effort         # trial 3 again, into an MCAP
name: effort
search: grid
seed: 0
fixed:
  mode: follower
  lead.short: true        # the paper's task 0.6 m forward and back, the other leaders shorter too
params:
  profile: [paper, trapezoid, minjerk, hit]
  arm: [relaxed, normal, stiff]
  T: [0.5, 1.0]           # [s] the FSM's primitive duration (Section IV-B)
baseline:
  mode: passive
objective: effort_ratio_to_passive
