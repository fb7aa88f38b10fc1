# Template of random:NNN (pybullet_data's procedural random_urdfs/NNN/NNN.urdf, 000-999);
# NNN is replaced by the three digits asked for.
description: pybullet_data procedural mesh NNN
objects:
  - source: random:NNN
    name: random_NNN
