description: a small indoor scene on the table (a coffee table with a mug and a duck, a teddy beside it, a box)
object_radius: 0.06
hemisphere:
  radius: 0.42                  # [m] the group is larger than one object
objects:
  - source: pybullet_data:table/table.urdf
    name: coffee_table
    radius: 0.11
    offset: [0.0, -0.03]
  - source: pybullet_data:objects/mug.urdf
    name: mug
    radius: 0.035
    stands_on: coffee_table
    offset: [0.03, -0.06]
  - source: pybullet_data:duck_vhacd.urdf
    name: duck
    radius: 0.035
    rpy_deg: [90.0, 0.0, 30.0]
    stands_on: coffee_table
    offset: [-0.03, 0.0]
  - source: pybullet_data:teddy_vhacd.urdf
    name: teddy
    radius: 0.07
    rpy_deg: [90.0, 0.0, -90.0]
    offset: [0.0, 0.13]
  - source: pybullet_data:cube.urdf
    name: box
    radius: 0.04
    color: [0.2, 0.5, 0.8, 1.0]
    offset: [0.06, -0.17]
