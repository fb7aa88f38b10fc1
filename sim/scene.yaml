# Shared layout of every scene; sim/objects/<name>.yaml names the object and what differs.
# World frame: robot base at the origin, z up, the object in front of the robot (+x).
#
# The robot stands on a pedestal whose top is the base (z = 0). The table top is 1 cm
# below the base, 0.8 m deep and 1 m wide, its near edge 15 cm in front of the base.
# The object is normalised to a bounding sphere of 12 cm radius and stands on the table
# 0.45 m in front of the base; the camera looks at it from a hemisphere of 0.4 m radius
# (the paper's 2 m hemisphere around a ~0.6 m ShapeNet object, scaled to a UR5's reach).
# Most of the hemisphere is reachable for every shipped arm; the unreachable views are the
# far side at low elevation (the shares: docs/missions.md, "The scene").
object_radius: 0.12           # [m]
object_xy: [0.45, 0.0]        # [m]
object_clearance: 0.01        # [m] the arm keeps this far from the object (planning, reach, checks)
default_color: [0.75, 0.75, 0.75, 1.0]   # meshes whose file gives no colour
table:
  size: [0.8, 1.0, 0.04]      # [m] x (depth), y (width), thickness
  center_xy: [0.55, 0.0]      # [m]
  top_z: -0.01                # [m]
  color: [0.55, 0.42, 0.3, 1.0]
  legs: true
ground:
  z: -0.75                    # [m]
  size: 6.0                   # [m]
  square: 0.25                # [m] checkerboard square on the floor
# A room of plain walls around the object, drawn only (not collided with; beyond the reach of
# all shipped arms but the UR10, see scene.WallsConfig). Without it low views
# see past the floor into the renderer's empty, saturated white sky, where the network's
# logit-normal uncertainty did not follow its error (docs/missions.md, "The scene"). Every
# wall point lies within the camera's
# 3 m far plane from the hemisphere.
walls:
  half_size: 1.5              # [m] from object_xy to each wall
  top_z: 1.5                  # [m]
  color: [0.62, 0.66, 0.7, 1.0]
pedestal:
  size_xy: [0.3, 0.3]         # [m]
# The table top and the floor carry sim/assets/checker.png: light greys 0.8 / 0.6, in
# squares large enough not to alias at the network's 32-64 px (a finer, higher-contrast
# board did: docs/missions.md, "The scene").
checker_square: 0.1           # [m] checkerboard square on the table top
hemisphere:
  radius: 0.4                 # [m]
  min_elevation_deg: 15.0
  max_elevation_deg: 90.0
