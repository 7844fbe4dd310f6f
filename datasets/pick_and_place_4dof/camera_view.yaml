# Camera view for `ident frame --design` on the pick-and-place robot (seed 002, Fig. 6-8: cameras
# fixed above the table, an LED on the gripper). Illustrative layout [EST]: the seed gives no
# camera pose. Robot base frame, m, rad.
camera:                        # approximate pose of the camera frame (a rough guess is enough)
  xyz: [-0.65, 0.0, 1.8]       # above the table, 1.8 m over the rail axis
  rpy: [3.14159, 0.0, 1.5708]  # looking down (camera +z = robot -z), image x along the rail
field_of_view:                 # a cone about the optical axis
  half_angle: 0.5              # rad
  near: 0.5                    # m
blind:                         # the camera mount's crossbar hides the marker below it
  - {name: crossbar_shadow, center: [-0.65, 0.0, 0.1], size: [1.0, 0.2, 1.0]}
margin: 0.02                   # m
