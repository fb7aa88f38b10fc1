description: pybullet_data's racecar (MIT RACECAR, chassis, wheels, lidar, stereo camera)
objects:
  - source: pybullet_data:racecar/racecar.urdf
    name: car
