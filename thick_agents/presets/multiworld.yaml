# Table 1, Multiworld (MW) column. An overlay: only what differs from the defaults
# (thick_agents/config.py). `thick config show multiworld` prints the resolved config.
# The high level's action loss is the Gaussian NLL (Table 1, MW), chosen by the continuous
# action space.
data:
  prioritize_ends: false       # Table 1 (MW): no terminations to prioritise
world_model:
  predict_discount: false      # output heads i, r (no termination)
  sparsity_scale: 25.0         # Table 1 (MW)
high_level:
  alpha_action: 0.1            # Table 1 (MW)
  alpha_time: 0.1              # Table 1 (MW)
