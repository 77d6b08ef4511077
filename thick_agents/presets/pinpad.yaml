# Table 1, VisualPinPad (VPP) column. An overlay: only what differs from the defaults
# (thick_agents/config.py). `thick config show pinpad` prints the resolved config.
data:
  prioritize_ends: false       # Table 1 (VPP): no terminations to prioritise
world_model:
  predict_discount: false      # output heads i, r (no termination)
  sparsity_scale: 1.0          # Table 1 (VPP)
high_level:
  # the release's thick_pinpad block (thick_act, thick_time 0.1); Table 1 says 1 for VPP, Suppl. D
  # 0.1 "during task-free exploration", which the PinPad protocol's Plan2Explore replay is.
  # --set alpha_action=1 --set alpha_time=1 for Table 1.
  alpha_action: 0.1
  alpha_time: 0.1
