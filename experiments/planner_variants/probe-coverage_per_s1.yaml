# probe-coverage ranked by its score per second: score / (1 s + the Ruckig duration of the straight
# joint-space move to the candidate) (motion_cost_s)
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
max_arm_image_fraction: 0.25  # leave out the candidates where the arm would cover more than
                              # a quarter of the image: such an image, a reference of its
                              # neighbours, lowers their renders (docs/planner-evaluation.md)
motion_attempts: 5
motion_cost_s: 1.0            # the time a view costs besides the move [s]
save_uncertainty: true    # render and save the uncertainty map of each chosen view
map_resolution: [30, 30]  # (height, width) [px] of that map
fusion:
  probes: 48              # probe views over the hemisphere's band
