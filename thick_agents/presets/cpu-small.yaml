# A small model for CPU work: tests, benchmarks and the demo. Same method, smaller sizes:
# 32x32 images, CNN depth 16, h = 128, z = 16 categoricals x 16 classes (fewer and smaller
# than the paper's 32 x 32), context 8, MLPs of 128, high level Q_θ and P_θ 2 x 128 and F_θ the
# release's layout scaled down (trunk 3 x 1024 -> 2 x 256, the â/Δτ̂/r̂ heads 2 x 1024 -> 1 x 256,
# the ẑ head 1 x 256).
# Loss scales follow the MiniHack column of Table 1. An overlay: only what differs from the
# defaults (thick_agents/config.py); `thick config show cpu-small` prints the resolved config.
data:
  image_size: 32
  replay_capacity: 200000
world_model:
  context_dim: 8
  deter_dim: 128
  stoch_categoricals: 16
  stoch_classes: 16
  hidden_dim: 128
  cnn_depth: 16
  head_layers: 2
  head_units: 128
  # Contexts at CPU budgets (beyond the paper): beta^sparse is set online so that ~10 % of the
  # steps change the context (target_change_rate, default 0.1), and shut gates can reopen. A fixed
  # beta (10, Table 1's MiniHack value, in the release's convention) shuts every gate within ~250
  # updates on KeyRoom's scripted data and they never reopen (docs/results/contexts.md). For the
  # paper's fixed beta: --set sparsity_scale=10 --set gate_grad=exact.
  sparsity_scale: auto
  gate_grad: surrogate
  # The gate (beyond the paper and the release, whose g^p and g^g are one linear layer each): one
  # hidden layer of hidden_dim ELU units in each, and half the default dual step on log beta. With
  # the linear gate WaterCrossing's ring pickup shares the rate budget with the empty PICKUPs and
  # the river crossing and is dropped below a change rate of ~0.16; after 2000 updates this gate
  # keeps 98-100 % of KeyRoom's key pickups (seeds 0, 1) and 99.4 % of the ring pickups at rate
  # 0.078 (seed 0; seeds 1 and 2: 76.9 % and 59.3 %) (docs/results/contexts.md). The faster step
  # (0.003) closes it before it has learned where to open (~50 % by update 1000). The release's
  # gate: --set gate_layers=0 --set sparsity_lr=0.003 (thick_agents.config.LINEAR_GATE).
  gate_layers: 1
  sparsity_lr: 0.0015
  # torch's GRU cell, initialisation and Adam epsilon (beyond the release, whose cell, Glorot init and
  # Keras epsilon are the defaults and every paper preset's): measured on KeyRoom's contexts (seed 0,
  # 2000 updates, docs/results/release-fidelity.md) the release's three give 69.8 % of the key pickups
  # at a change rate of 0.56 (beta at its ceiling), torch's cell alone 88.3 % at 0.151, torch's init
  # and epsilon alone 58.7 % at 0.113, and torch's three 95.5 % at 0.148 (97.8 % at 0.086 before
  # the other fields of that issue).
  gru: torch
  lr: 3.0e-4                   # faster learning for short CPU runs
high_level:
  hl_actions: 3                # Table 1 (MH)
  hl_ap_layers: 2
  hl_ap_units: 128
  hl_f_layers: 2                # the release's layout at a CPU budget (see the top)
  hl_f_units: 256
  hl_head_layers: 1
  use_terminations: true       # Table 1 (MH)
  hl_lr: 3.0e-4
optim:                         # torch's init and Adam epsilon: see gru above
  init: torch
  adam_eps_convention: torch
behavior:
  actor_layers: 2
  actor_units: 128
  critic_layers: 2
  critic_units: 128
  lh_critic_layers: 2
  lh_critic_units: 128
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
loop:
  prefill: 500
plan2explore:                  # DreamerV2's defaults with 2 x 128 MLPs as the rest of this preset
  disag_layers: 2
  disag_units: 128
director:                      # danijar/director's defaults; goal autoencoder 2 x 128 like the other MLPs
  goal_vae_layers: 2
  goal_vae_units: 128
  goal_vae_lr: 3.0e-4
