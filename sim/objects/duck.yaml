description: pybullet_data's textured rubber duck
objects:
  - source: pybullet_data:duck_vhacd.urdf
    name: duck
    rpy_deg: [90.0, 0.0, 0.0]     # the mesh is y-up
