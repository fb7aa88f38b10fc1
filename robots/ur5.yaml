# Universal Robots UR5 with a wrist camera.
loader: ur5                     # example_robot_data.load("ur5")
tool_frame: tool0               # flange frame; its z axis is the approach axis
tool_to_camera:                 # camera 4 cm in front of the flange, 3 cm off-axis
  xyz: [0.0, -0.03, 0.04]       # [m] in tool0 axes
  rpy_deg: [0.0, 0.0, 0.0]      # OpenCV camera axes = tool0 axes: optical axis = tool z
# Camera housing for collision checking: a box of these edge lengths [m] (image x, image y,
# optical axis) behind the lens, on the tool's link, so the camera cannot be driven into
# the object or the table. A small industrial RGB camera (e.g. an Intel RealSense D405 is
# 42 × 42 × 23 mm) fits inside.
camera_box_size: [0.04, 0.04, 0.03]
base_pose:
  xyz: [0.0, 0.0, 0.0]
  rpy_deg: [0.0, 0.0, 0.0]
# Position limits narrowed from the URDF's ±2π to ±π (one turn per joint, as a cable-managed
# UR is usually configured); shoulder_lift kept above the mounting plane.
lower_limits: [-3.1416, -3.1416, -3.1416, -3.1416, -3.1416, -3.1416]
upper_limits: [ 3.1416,  0.0,     3.1416,  3.1416,  3.1416,  3.1416]
# velocity_limits: from the URDF (3.15 rad/s base joints, 3.2 rad/s wrist)
# Acceleration: UR's e-Series/CB3 controllers default to a joint acceleration of 1.4 rad/s²
# for movej and allow up to 40 rad/s² ("UR Script manual"); the MoveIt ur configs use 5.
# We take 5 rad/s² for every joint.
acceleration_limits: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
# Jerk: UR publishes none; 50 rad/s³ (10× the acceleration limit per second) is the value
# commonly used with Ruckig for UR arms.
jerk_limits: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0]
home: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
