# Table 1, MiniHack (MH) column. An overlay: only what differs from the defaults
# (thick_agents/config.py, whose sparsity_scale 10 is already MH's). `thick config show minihack`
# prints the resolved config.
high_level:
  hl_actions: 3                # Table 1 (MH)
  use_terminations: true       # Table 1 (MH): episodes end (death, the goal), d_t ends a segment
