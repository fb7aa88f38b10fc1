# The wrist camera's image; its mount on the tool is in robots/<name>.yaml (tool_to_camera).
# 200×200 as the paper's synthetic data. A 50° field of view shows the 12 cm object
# (radius) from the 0.4 m hemisphere with its bounding sphere at 68 % of the image height.
width: 200                    # [px]
height: 200                   # [px]
fov_deg: 50.0                 # [deg] vertical (square pixels)
near: 0.02                    # [m]
far: 3.0                      # [m]
noise_std: 0.0                # RGB noise std on the 0-1 scale; the paper's simulator: 2/255 = 0.00784
# Lighting is fixed in code (arm_nbv.sim.render.LIGHTING): one white directional light from
# above, behind and left of the robot (direction (-0.4, 0.3, 1.0)), ambient 0.6, diffuse
# 0.35, specular 0.05, no shadows; every view of every scene is lit the same way.
