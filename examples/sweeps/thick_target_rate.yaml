# The adaptive beta (beyond the paper; cpu-small's default): sparsity_scale "auto" sets beta^sparse
# online so that a fraction target_change_rate of the steps changes the context. Sweep that
# fraction instead of beta itself; each trial reports the rate it reached as wm/change_rate.
#
#   thick sweep --config examples/sweeps/thick_target_rate.yaml
env: thick/Corridor-v0
algos: [thick-dreamer]
seeds: 3
steps: 800
episodes: 20
preset: cpu-small
grid:
  sparsity_scale: [auto]
  target_change_rate: [0.05, 0.1, 0.2]
backend: ray
out: runs/sweeps/thick_target_rate
