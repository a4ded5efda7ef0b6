# The follower's admittance gains and the FSM's T tuned by optuna's TPE sampler for the least
# effort of the leader against the passive follower, in the paper's task under the normal arm:
# the passive trial runs first (the baseline of `effort_ratio_to_passive`), then the study asks
# for 40 trials in batches of the worker count; a trial that falls counts as the worst.
#
#   cocarry sweep examples/sweep_optuna.yaml            # into sweep-tune/, on every core
#   cocarry sweep examples/sweep_optuna.yaml --limit 8  # a taste; the same command goes on
name: tune
search: optuna
seed: 0
trials: 40
fixed:
  mode: follower
  profile: paper
  arm: normal
  lead.short: true
params:
  k_xy: {low: 20, high: 120, log: true}  # [N/m] the stiffness k on x and y (Section V-A)
  b_xy: {low: 40, high: 200, log: true}  # [N·s/m] the damping b
  T: {low: 0.5, high: 1.5}               # [s] the FSM's primitive duration (Section IV-B)
baseline:
  mode: passive
objective: effort_ratio_to_passive
