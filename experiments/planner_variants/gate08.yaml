# The network's utility times the angular gain: each reachable candidate scores
# (u / max u) ** utility_exponent * (g / max g), u its mean predicted uncertainty (paper
# Eq. 3, from its 5 nearest images), g its smallest angle to the views taken (what
# max-view-distance maximises).
strategy: uncertainty-coverage
initial_views: 2
budget: 20
candidates: 50
min_angle_deg: 0.0
max_angle_deg: 60.0
max_references: 5         # nearest collected images per candidate (N)
resolution: [60, 60]      # (height, width) [px] of the uncertainty rendering
rays_per_view: 64         # rays averaged per candidate, every candidate (no pre-screen here)
steps: null
max_samples: 250
motion_attempts: 5
save_uncertainty: true
map_resolution: [30, 30]
fusion:
  rule: gate
  gate: 0.8
  handover_views: null    # never hand over to the angle alone
