# Franka Emika Panda with a camera on the hand.
loader: panda                   # example_robot_data.load("panda")
tool_frame: panda_hand          # its z axis points out between the fingers
tool_to_camera:                 # camera on the hand, 5 cm off-axis, looking along the fingers
  xyz: [0.05, 0.0, 0.04]        # [m] in panda_hand axes
  rpy_deg: [0.0, 0.0, -90.0]    # image x along the hand's −y axis, optical axis = hand z
# Camera housing for collision checking: a box of these edge lengths [m] (image x, image y,
# optical axis) behind the lens, on the tool's link, so the camera cannot be driven into
# the object or the table. A small industrial RGB camera (e.g. an Intel RealSense D405 is
# 42 × 42 × 23 mm) fits inside.
camera_box_size: [0.04, 0.04, 0.03]
base_pose:
  xyz: [0.0, 0.0, 0.0]
  rpy_deg: [0.0, 0.0, 0.0]
locked_joints:                  # fingers are not planned; held half open
  panda_finger_joint1: 0.02
  panda_finger_joint2: 0.02
# Position and velocity limits: from the URDF (Franka's datasheet values).
# Acceleration and jerk: Franka's "Robot and interface specifications" (libfranka docs):
# q̈_max = [15, 7.5, 10, 12.5, 15, 20, 20] rad/s², q⃛_max = [7500, 3750, 5000, 6250, 7500,
# 10000, 10000] rad/s³; we use a third of the acceleration and a hundredth of the jerk,
# the margins Franka advises for smooth, non-reflex-triggering motion.
acceleration_limits: [5.0, 2.5, 3.3, 4.2, 5.0, 6.7, 6.7]
jerk_limits: [75.0, 37.5, 50.0, 62.5, 75.0, 100.0, 100.0]
home: [0.0, -0.7854, 0.0, -2.3562, 0.0, 1.5708, 0.7854]
