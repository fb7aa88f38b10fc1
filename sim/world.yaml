# How the simulator executes trajectories (arm_nbv.sim.World.execute).
time_step: 0.004166666666666667   # [s] 1/240: PyBullet's default rate; kinematic mode samples at it too
goal_tolerance: 0.01              # [rad] physics mode: largest joint error at the end
kinematic_goal_tolerance: 1.0e-6  # [rad] kinematic mode sets the joints exactly
contact_distance: 0.0             # [m] closer than this counts as a contact (0 = touching)
position_gain: 0.5                # PyBullet POSITION_CONTROL gains
velocity_gain: 1.0
settle_time: 0.5                  # [s] longest hold at the goal after the trajectory ends
gravity: 9.81                     # [m/s^2] physics mode
stop_on_contact: true             # stop at the first contact
tracking_margin: 0.01             # [m] physics mode: the object's clearance is widened by this in planning, and
                                  #     execution stops where the arm strays farther from the commanded one
distance_probe: 0.1               # [m] physics mode: object distances beyond this are reported as inf
