# max-view-distance without the candidates where the arm would cover more than 0.10 of the image
# (max_arm_image_fraction: 0.10)
strategy: max-view-distance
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
max_arm_image_fraction: 0.10
motion_attempts: 5
save_uncertainty: true    # render and save the uncertainty map of each chosen view
map_resolution: [30, 30]  # (height, width) [px] of that map
