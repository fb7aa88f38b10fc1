description: pybullet_data's teddy bear (convex decomposition)
objects:
  - source: pybullet_data:teddy_vhacd.urdf
    name: teddy
    rpy_deg: [90.0, 0.0, 0.0]     # the mesh is y-up
