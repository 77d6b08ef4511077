# How to tune THICK (the paper, Suppl. B "How to tune"): search mainly over the sparsity loss
# scale beta^sparse in {0.1, 1, 5, 10, 25, 50}; one seed is typically enough to find the beta
# that gives few, but not too few, context changes. Read wm/change_rate (Tune's reports, one per
# checkpoint) next to the success rate in compare.json.
#
#   thick sweep --config examples/sweeps/thick_beta.yaml
#   thick sweep --config examples/sweeps/thick_beta.yaml --address auto   # on a running Ray cluster
env: thick/Corridor-v0
algos: [thick-dreamer]
seeds: 1
steps: 800
episodes: 20
preset: cpu-small
overrides:
  gate_grad: exact          # the paper's fixed beta: exact ReTanh gradients (cpu-small's comment)
grid:
  sparsity_scale: [0.1, 1, 5, 10, 25, 50]
backend: ray
cpus_per_trial: 1
out: runs/sweeps/thick_beta
