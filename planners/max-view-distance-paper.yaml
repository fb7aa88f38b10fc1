# The farthest-view baseline as the paper's code computes it (dmar-bonn/neu-nbv,
# max_distance_planner.py): the mean cosine distance 1 - cos to only the views taken within
# cosine distance 0.6; a candidate with none that near counts as the farthest. Its local
# candidates change the view by at least 0.2 rad (11.46°).
strategy: max-view-distance-paper
initial_views: 2
budget: 20
candidates: 50
min_angle_deg: 11.459156  # 0.2 rad, the paper's minimum view change
max_angle_deg: 60.0
max_references: 5         # used only to render the chosen view's uncertainty map
resolution: [60, 60]
rays_per_view: 144
steps: null
max_samples: 250
motion_attempts: 5
save_uncertainty: true    # render and save the uncertainty map of each chosen view
map_resolution: [30, 30]  # (height, width) [px] of that map
