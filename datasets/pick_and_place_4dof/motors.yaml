# Motor datasheets for `ident size` on the 4-DOF pick-and-place robot (motor side, SI units:
# N·m, rad/s, W). [SEED] seed 002 §II-C: a brushless motor rated 250 W was chosen for beta.
# Every number is [EST]: catalogue-like values of servo motors of the named power (3000 rpm =
# 314 rad/s nominal), chosen here; the seed gives none.
motors:
  z0b:    # linear unit (belt drive, 2π/0.2 rad per m)
    nominal_torque: 2.39
    peak_torque: 7.16
    nominal_speed: 314.0
    max_speed: 524.0
    rated_power: 750.0
  alpha:  # parallelogram
    nominal_torque: 0.32
    peak_torque: 0.95
    nominal_speed: 314.0
    max_speed: 524.0
    rated_power: 100.0
  beta:   # arm rotation [SEED] 250 W
    nominal_torque: 0.25
    peak_torque: 1.0
    nominal_speed: 1000.0
    max_speed: 1300.0
    rated_power: 250.0
  gamma:  # gripper rotation
    nominal_torque: 0.16
    peak_torque: 0.48
    nominal_speed: 314.0
    max_speed: 524.0
    rated_power: 50.0
