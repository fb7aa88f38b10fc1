# The uncertainty each candidate's image would remove at 48 probe views, as the network
# predicts it from an image it renders there and takes as a reference: the 8 best
# candidates by probe-coverage's score are imagined, the rest follow in that order.
strategy: uncertainty-reduction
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
max_arm_image_fraction: 0.25  # leave out the candidates where the arm would cover more than
                              # a quarter of the image: such an image, a reference of its
                              # neighbours, lowers their renders (docs/planner-evaluation.md)
motion_attempts: 5
save_uncertainty: true
map_resolution: [30, 30]
fusion:
  probes: 48              # probe views over the hemisphere's band
  reduction_screen: 8
  imagined_resolution: [32, 32]
