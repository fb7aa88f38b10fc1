# probe-coverage with every reachable candidate, as shipped before the arm bound
# (no max_arm_image_fraction): the earlier experiments' probe-coverage
strategy: probe-coverage
initial_views: 2
budget: 20
candidates: 50
min_angle_deg: 0.0
max_angle_deg: 60.0
max_references: 5         # used only to render the chosen view's uncertainty map
resolution: [60, 60]
rays_per_view: 144
steps: null
max_samples: 250
motion_attempts: 5
save_uncertainty: true    # render and save the uncertainty map of each chosen view
map_resolution: [30, 30]  # (height, width) [px] of that map
fusion:
  probes: 48              # probe views over the hemisphere's band
