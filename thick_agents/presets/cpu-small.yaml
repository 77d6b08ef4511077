# A small model for CPU work: tests, benchmarks and the demo. Same method, smaller sizes:
# 32x32 images, CNN depth 16, h = 128, z = 16 categoricals x 16 classes (fewer and smaller
# than the paper's 32 x 32), context 8, MLPs of 128, high level 2 x 128 / 3 x 256.
# Loss scales follow the MiniHack column of Table 1.
name: cpu-small
image_size: 32
batch_size: 16
seq_len: 50
prioritize_ends: true
use_context: true
context_dim: 8
deter_dim: 128
stoch_categoricals: 16
stoch_classes: 16
hidden_dim: 128
gate_noise: 0.1
cnn_depth: 16
head_layers: 2
head_units: 128
predict_discount: true
# Contexts at CPU budgets (beyond the paper): beta^sparse is set online so that ~10 % of the steps
# change the context, and shut gates can reopen. A fixed beta (10, Table 1's MiniHack value, in the
# release's convention) shuts every gate within ~250 updates on KeyRoom's scripted data and they
# never reopen (README, "Context quality"). For the paper's fixed beta: --set sparsity_scale=10
# --set gate_grad=exact.
sparsity_scale: auto
target_change_rate: 0.1
gate_grad: surrogate
sparsity_lr: 0.003
pred_scale: 1.0
kl_scale: 1.0
kl_balance: 0.8
kl_free: 0.0
lr: 3.0e-4                   # faster learning for short CPU runs
adam_eps: 1.0e-5
weight_decay: 1.0e-6
grad_clip: 100.0
hl_actions: 3
hl_ap_layers: 2
hl_ap_units: 128
hl_f_layers: 3
hl_f_units: 256
use_terminations: true
alpha_action: 1.0
alpha_state: 1.0
alpha_time: 1.0
alpha_reward: 1.0
hl_kl_balance: 0.8
hl_lr: 3.0e-4
discount: 0.99
imag_horizon: 15
value_balance: 0.9
lambda_: 0.95
lh_critic_layers: 2
lh_critic_units: 128
lh_critic_lr: 2.0e-4
long_critic_input: coarse_prior  # v_chi trained on [c, z^c ~ p^c], what Eq. 19 evaluates it on (release; paper silent)
long_horizon_scale: 0.025
mcts_simulations: 100
mcts_discount: 0.997
# behaviour and agent loop (DreamerV2 defaults otherwise)
actor_layers: 2
actor_units: 128
critic_layers: 2
critic_units: 128
actor_lr: 3.0e-4
critic_lr: 3.0e-4
train_every: 5
prefill: 500
replay_capacity: 200000
# Plan2Explore (DreamerV2's expl.py / configs.yaml: ensemble of 10 predicting z_(t+1) from [s_t, a_t],
# disagreement = std across members, intrinsic scale 1, extrinsic 0) with 2 x 128 MLPs as the rest of this preset
disag_models: 10
disag_target: stoch
disag_layers: 2
disag_units: 128
disag_lr: 3.0e-4
disag_action_cond: true
disag_offset: 1
disag_log: false
disag_stat: std
expl_intr_scale: 1.0
expl_extr_scale: 0.0
# Director (danijar/director configs.yaml defaults; goal autoencoder 2 x 128 like the other MLPs here)
skill_duration: 8
skill_categoricals: 8
skill_classes: 8
director_horizon: 16
manager_extr_weight: 1.0
manager_expl_weight: 0.1
goal_vae_layers: 2
goal_vae_units: 128
goal_vae_lr: 3.0e-4
goal_kl_target: 10.0
