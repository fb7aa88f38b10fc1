description: pybullet_data's red mug
objects:
  - source: pybullet_data:objects/mug.urdf
    name: mug
