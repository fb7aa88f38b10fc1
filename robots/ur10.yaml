# Universal Robots UR10 with a wrist camera.
loader: ur10                    # example_robot_data.load("ur10")
tool_frame: tool0
tool_to_camera:
  xyz: [0.0, -0.03, 0.04]       # [m] in tool0 axes
  rpy_deg: [0.0, 0.0, 0.0]      # optical axis = tool z
# Camera housing for collision checking: a box of these edge lengths [m] (image x, image y,
# optical axis) behind the lens, on the tool's link, so the camera cannot be driven into
# the object or the table. A small industrial RGB camera (e.g. an Intel RealSense D405 is
# 42 × 42 × 23 mm) fits inside.
camera_box_size: [0.04, 0.04, 0.03]
base_pose:
  xyz: [0.0, 0.0, 0.0]
  rpy_deg: [0.0, 0.0, 0.0]
# example-robot-data ships no SRDF for the UR10; its links are named like the UR5's and
# the UR5's disabled pairs (adjacent and never-colliding links) hold for it too.
srdf: ur_description/srdf/ur5.srdf
lower_limits: [-3.1416, -3.1416, -3.1416, -3.1416, -3.1416, -3.1416]
upper_limits: [ 3.1416,  0.0,     3.1416,  3.1416,  3.1416,  3.1416]
# velocity_limits: from the URDF (2.16 rad/s base and shoulder, 3.15 elbow, 3.2 wrist)
# Acceleration and jerk: as for the UR5 (no vendor figure for jerk), halved on the two
# heavy base joints, which carry the UR10's longer links.
acceleration_limits: [2.5, 2.5, 5.0, 5.0, 5.0, 5.0]
jerk_limits: [25.0, 25.0, 50.0, 50.0, 50.0, 50.0]
home: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
