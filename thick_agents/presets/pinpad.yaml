# Table 1, VisualPinPad (VPP) column; DreamerV2 defaults where Table 1 is silent.
name: pinpad
image_size: 64
batch_size: 16
seq_len: 50
prioritize_ends: false       # Table 1
use_context: true
context_dim: 16              # Table 1
deter_dim: 256               # Table 1
stoch_categoricals: 32       # Table 1: 32 x 32
stoch_classes: 32
hidden_dim: 256              # Table 1: MLP features per layer
gate_noise: 0.1              # GateL0RD default
cnn_depth: 48                # DreamerV2
head_layers: 4               # DreamerV2 reward/discount heads 4 x 400
head_units: 400
predict_discount: false      # output heads i, r (no termination)
sparsity_scale: 1.0          # Table 1 (VPP)
sparsity_convention: release  # Table 1's beta as the authors tuned it: (beta + 1) / C per gate unit and
                             # step (their loss: mean over batch, time and units, scaled by beta, plus the
                             # same mean unscaled); "eq30" would weigh Eq. 30's sum over units by beta
# Where the paper is silent, the authors' release (CognitiveModeling/THICK):
gate_input: embedding        # GateL0RD reads the elu(Dense([z, a])) embedding that also feeds the GRU
coarse_prior_layers: 3       # p^c: 3 x hidden on [a, c, z_{t-1}] -> deter, concatenated with z_{t-1}
gate_noise_always: true      # ctxt_always_sample: gate noise in training, imagination and acting
decoupled_weight_decay: true  # weights x (1 - 1e-6) per step
reward_transform: tanh       # clip_rewards: tanh
gate_grad: exact             # the paper's ReTanh gradient (shut gates get none)
pred_scale: 1.0
kl_scale: 1.0
kl_balance: 0.8
kl_free: 0.0                 # DreamerV2 default
lr: 1.0e-4
adam_eps: 1.0e-5             # DreamerV2
weight_decay: 1.0e-6         # DreamerV2
grad_clip: 100.0             # DreamerV2
hl_actions: 5                # Table 1 (VPP)
hl_ap_layers: 3
hl_ap_units: 200
hl_f_layers: 5
hl_f_units: 1024
use_terminations: false      # Table 1 (VPP)
alpha_action: 0.1            # the release's thick_pinpad (thick_act 0.1); Table 1 says 1 for VPP, Suppl. D 0.1
                             # "during task-free exploration", which the PinPad protocol's Plan2Explore replay is
alpha_state: 1.0
alpha_time: 0.1              # the release's thick_time 0.1 (as alpha_action); --set alpha_time=1 for Table 1
alpha_reward: 1.0
hl_kl_balance: 0.8
hl_lr: 1.0e-4
discount: 0.99
imag_horizon: 15
value_balance: 0.9
lambda_: 0.95
lh_critic_layers: 4
lh_critic_units: 400
lh_critic_lr: 2.0e-4
long_critic_input: coarse_prior  # v_chi trained on [c, z^c ~ p^c], what Eq. 19 evaluates it on (release; paper silent)
long_horizon_scale: 0.025
mcts_simulations: 100
mcts_discount: 0.997
# agent loop (Table 1 is silent: DreamerV2-like)
train_every: 5
prefill: 5000
# Plan2Explore (DreamerV2's expl.py / configs.yaml: ensemble of 10 predicting z_(t+1) from [s_t, a_t],
# disagreement = std across members, intrinsic scale 1, extrinsic 0)
disag_models: 10
disag_target: stoch
disag_layers: 4
disag_units: 400
disag_lr: 3.0e-4
disag_action_cond: true
disag_offset: 1
disag_log: false
disag_stat: std
expl_intr_scale: 1.0
expl_extr_scale: 0.0
# Director (Hafner et al. 2022, danijar/director configs.yaml defaults; train_every 5 as above, the paper's change from 16)
skill_duration: 8
skill_categoricals: 8
skill_classes: 8
director_horizon: 16
manager_extr_weight: 1.0
manager_expl_weight: 0.1
goal_vae_layers: 4
goal_vae_units: 512
goal_vae_lr: 1.0e-4
goal_kl_target: 10.0
