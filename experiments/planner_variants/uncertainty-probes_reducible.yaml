# uncertainty-probes with each probe weighted by its reducibility (fusion.probe_weights: reducibility):
# how much the network's uncertainty there rises per radian when its nearest view is left out;
# the candidates where the arm would cover more than 0.25 of the image left out
strategy: uncertainty-probes
initial_views: 2
budget: 20
candidates: 50
min_angle_deg: 0.0
max_angle_deg: 60.0
max_references: 5         # nearest collected images per probe view (N)
resolution: [60, 60]      # (height, width) [px] of the probes' uncertainty rendering
rays_per_view: 64         # rays averaged per probe view
steps: null
max_samples: 250
max_arm_image_fraction: 0.25
motion_attempts: 5
save_uncertainty: true
map_resolution: [30, 30]
fusion:
  probes: 48              # probe views over the hemisphere's band
  probe_weights: reducibility
