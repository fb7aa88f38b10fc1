# UFACTORY xArm7 (7 joints) with a wrist camera.
loader: xarm7                   # example_robot_data.load("xarm7")
tool_frame: link_eef            # flange frame; its z axis is the approach axis
tool_to_camera:                 # camera 4 cm in front of the flange, 3 cm off-axis
  xyz: [0.0, -0.03, 0.04]       # [m] in link_eef axes
  rpy_deg: [0.0, 0.0, 0.0]      # OpenCV camera axes = link_eef axes: optical axis = flange z
# Camera housing for collision checking: a box of these edge lengths [m] (image x, image y,
# optical axis) behind the lens, on the flange's link (see ur5.yaml).
camera_box_size: [0.04, 0.04, 0.03]
base_pose:
  xyz: [0.0, 0.0, 0.0]
  rpy_deg: [0.0, 0.0, 0.0]
# Position limits: the URDF's, except the four roll joints (1, 3, 5, 7), narrowed from ±2π to
# ±π (one turn each, as for the UR arms).
lower_limits: [-3.1416, -2.059, -3.1416, -0.19198, -3.1416, -1.69297, -3.1416]
upper_limits: [ 3.1416,  2.0944, 3.1416,  3.927,    3.1416,  3.14159,  3.1416]
# velocity_limits: from the URDF (3.14 rad/s every joint)
# Acceleration and jerk: UFACTORY publishes no per-joint jerk; we take the UR presets'
# conservative 5 rad/s² and 50 rad/s³ for every joint (the xArm controller accepts
# considerably larger joint accelerations).
acceleration_limits: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
jerk_limits: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 50.0]
home: [0.0, -0.9, 0.0, 0.6, 0.0, 1.2, 0.0]   # camera 45 cm up, looking down at the table in front
