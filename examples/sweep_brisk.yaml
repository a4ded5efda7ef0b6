# The paper's reversal (Section II-A) at a brisk carrying pace: cruise 0.3, 0.35 and 0.4 m/s,
# distance 1.40-1.60 m, the leader starting at 2.9, 3.0 or 3.1 s (a fifth of a step apart:
# whether a brisk walk stays up turns on the gait's phase at the partner's changes). Each task
# runs first under the passive follower (the baseline of `effort_ratio_to_passive`), then under
# the proactive one. 90 trials, about 1500 simulated seconds; the table's `status` counts falls.
#
#   cocarry sweep examples/sweep_brisk.yaml            # into sweep-brisk/, on every core
name: brisk
search: grid
seed: 0
fixed:
  mode: follower
  profile: paper
params:
  lead.speed: [0.3, 0.35, 0.4]                    # [m/s] cruise
  lead.distance: [1.4, 1.45, 1.5, 1.55, 1.6]      # [m]
  lead.hold_start: [2.9, 3.0, 3.1]                # [s]
baseline:
  mode: passive
objective: effort_ratio_to_passive
