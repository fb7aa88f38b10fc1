# Joint-space motion: OMPL planning, Ruckig timing, the checks before execution
# (arm_nbv.motion.MotionSettings; every key is documented there).

# --- planning (OMPL) ---
planner: rrt_connect            # rrt_connect | rrt | rrt_star | bit_star | prm
time_limit: 1.0                 # [s] planner budget; no path within it is PlanStatus.NO_PATH
range: 0.0                      # [rad] tree extension step; 0 lets OMPL choose (20% of the space extent)
try_direct: true                # check the straight joint-space line first; plan only if it collides
shortcut_rounds: 3              # rounds of OMPL's random partial shortcuts after the deterministic ones
shortcut_checks: 1500           # collision checks the shortcutting may spend (a count: same path on any machine)
# No point of any link moves more than this between two collision-checked states, so no
# obstacle (and no link) at least this thick can be passed through unnoticed.
collision_resolution: 0.01      # [m]

# --- timing (Ruckig) ---
velocity_scale: 1.0             # fraction of the robot YAML's velocity limits
acceleration_scale: 1.0         # fraction of its acceleration limits
jerk_scale: 1.0                 # fraction of its jerk limits
blend: true                     # pass through interior waypoints without stopping
blend_attempts: 3               # halvings of a colliding blend before stopping at that waypoint

# --- checks before execution ---
check_oversample: 4             # finite differences at (sim rate × this)
limit_tolerance: 1.0e-6         # relative tolerance on velocity, acceleration and jerk limits

seed: 0                         # seed of planning when no generator is passed
