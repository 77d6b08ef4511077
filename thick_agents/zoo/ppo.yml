# rl-zoo3 hyper-parameters for SB3 PPO on the THICK toolkit's image tasks.
#   python -m rl_zoo3.train --algo ppo --env thick/KeyRoom-Fixed-S5-v0 --gym-packages thick_agents \
#       -conf thick_agents/zoo/ppo.yml --seed 0 --device cpu -f logs
#   thick compare --env thick/KeyRoom-Fixed-S5-v0 --algo zoo:ppo ...   (trains through this file)
#
# Every task observes 64x64x3 uint8 images: CnnPolicy (NatureCNN, needs >= 36x36; SB3 scales the
# pixels to [0, 1] and moves the channels first). Rewards are sparse and bounded, and
# `thick compare` evaluates the saved model on the bare env (evaluate_model): no `normalize`,
# no `frame_stack` and no `env_wrapper` here (thick compare refuses entries with them).
# Starting points at the scale of Atari PPO (n_steps 128 x n_envs 8 per update, 4 epochs,
# entropy bonus 0.01 for the sparse rewards); not tuned on these tasks. n_timesteps follows the
# paper's scale (1e6 env steps, cf. its Suppl. on the Pin Pad data); `-n` / `thick compare --steps`
# overrides it.

# MiniHack (paper Sec. 3): discrete actions, episodes of 200-400 steps (thick_envs.TASKS).
thick/KeyRoom-Fixed-S5-v0: &minihack
  policy: 'CnnPolicy'
  n_envs: 8
  n_timesteps: !!float 1e6
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 2.5e-4
  clip_range: 0.1
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.01
  vf_coef: 0.5
  normalize: False
thick/EscapeRoom-v0: *minihack
thick/WandOfDeath-Advanced-v0: *minihack
thick/WaterCrossing-Ring-v0: *minihack
thick/River-v0: *minihack
# the release's key corridors (thick_envs.EXTRA_TASKS): KeyRoom's actions and episode length
thick/KeyCorridor-L2-v0: *minihack
thick/KeyCorridor-L4-v0: *minihack
thick/KeyCorridor-L6-v0: *minihack
thick/KeyCorridor-L8-v0: *minihack
thick/KeyCorridor-L10-v0: *minihack
thick/KeyCorridor-L12-v0: *minihack

# Visual Pin Pad (paper Sec. 3): 5 actions, a reward only for the full pad sequence, long
# episodes (2000 steps): longer rollouts and a slightly larger entropy bonus to keep exploring.
thick/PinPadThree-v0: &pinpad
  policy: 'CnnPolicy'
  n_envs: 8
  n_timesteps: !!float 1e6
  n_steps: 256
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 2.5e-4
  clip_range: 0.1
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.02
  vf_coef: 0.5
  normalize: False
thick/PinPadFour-v0: *pinpad
thick/PinPadFive-v0: *pinpad

# The CPU smoke-test corridors: thick compare's own `ppo` settings (n_steps 128, batch 64, one env),
# so that a few hundred steps make an update.
thick/Corridor-v0: &corridor
  policy: 'CnnPolicy'
  n_envs: 1
  n_timesteps: !!float 2e4
  n_steps: 128
  batch_size: 64
  normalize: False
thick/Corridor-Long-v0: *corridor
