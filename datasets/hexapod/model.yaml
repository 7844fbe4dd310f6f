# PaLiDA-like hexapod: six linear direct drives (vertical rails on the base), six struts of fixed
# length with a universal joint at the carriage and a spherical joint at the platform. Written as a
# platform with six pose coordinates and six legs (seed 000 sec. 2.4.2: legs = serial sub-chains
# from the base, closed at the platform anchors). All numbers are [EST] (README.md).
# Leg k: carriage sk (prismatic along the rail, actuated), universal joint uka (about base x) and
# ukb (about the new y, carrying the strut along its z axis); the strut's end, 0.8 m along z,
# meets platform anchor k (a point closure: the spherical joint).
name: PaLiDA-like hexapod
description: 6-DOF hexapod on vertical linear direct drives, struts 0.8 m, base radius 0.6 m, platform radius 0.2 m
gravity: [0.0, 0.0, -9.81]
platform:
  coordinates: [x, y, z, yaw, pitch, roll]     # R = Rz(yaw) Ry(pitch) Rx(roll), positions in m
  home: {z: 0.8692}                            # m: platform 0.669 m above the carriages at mid-stroke
  inertia: {mass: 6.0, com: [0.0, 0.0, 0.02], inertia_com: [0.075, 0.0, 0.0, 0.075, 0.0, 0.135]}
legs:
  - name: leg1
    platform: [0.1414, 0.1414, 0.0]          # anchor on the platform, platform frame (m)
    attach: [0.0, 0.0, 0.8]                            # end of the strut, strut frame
    joints:
      - {name: s1, type: prismatic, origin: {xyz: [0.5796, 0.1553, 0.0]}, axis: [0, 0, 1], home: 0.2,
         limits: {position: [0.0, 0.4], velocity: 1.5, acceleration: 15.0, torque: 600.0},
         inertia: {mass: 2.5, com: [0.0, 0.0, 0.0], inertia_com: [0.004, 0.0, 0.0, 0.004, 0.0, 0.004]},
         friction: {viscous: 40.0, coulomb: 15.0}}
      - {name: u1a, axis: [1, 0, 0], passive: true, home: 0.0207, friction: {viscous: 0.05}}
      - {name: u1b, axis: [0, 1, 0], passive: true, home: -0.5796,
         inertia: {mass: 0.8, com: [0.0, 0.0, 0.4], inertia_com: [0.043, 0.0, 0.0, 0.043, 0.0, 0.0002]}}
  - name: leg2
    platform: [0.0518, 0.1932, 0.0]          # anchor on the platform, platform frame (m)
    attach: [0.0, 0.0, 0.8]                            # end of the strut, strut frame
    joints:
      - {name: s2, type: prismatic, origin: {xyz: [-0.1553, 0.5796, 0.0]}, axis: [0, 0, 1], home: 0.2,
         limits: {position: [0.0, 0.4], velocity: 1.5, acceleration: 15.0, torque: 600.0},
         inertia: {mass: 2.5, com: [0.0, 0.0, 0.0], inertia_com: [0.004, 0.0, 0.0, 0.004, 0.0, 0.004]},
         friction: {viscous: 40.0, coulomb: 15.0}}
      - {name: u2a, axis: [1, 0, 0], passive: true, home: 0.5236, friction: {viscous: 0.05}}
      - {name: u2b, axis: [0, 1, 0], passive: true, home: 0.2618,
         inertia: {mass: 0.8, com: [0.0, 0.0, 0.4], inertia_com: [0.043, 0.0, 0.0, 0.043, 0.0, 0.0002]}}
  - name: leg3
    platform: [-0.1932, 0.0518, 0.0]          # anchor on the platform, platform frame (m)
    attach: [0.0, 0.0, 0.8]                            # end of the strut, strut frame
    joints:
      - {name: s3, type: prismatic, origin: {xyz: [-0.4243, 0.4243, 0.0]}, axis: [0, 0, 1], home: 0.2,
         limits: {position: [0.0, 0.4], velocity: 1.5, acceleration: 15.0, torque: 600.0},
         inertia: {mass: 2.5, com: [0.0, 0.0, 0.0], inertia_com: [0.004, 0.0, 0.0, 0.004, 0.0, 0.004]},
         friction: {viscous: 40.0, coulomb: 15.0}}
      - {name: u3a, axis: [1, 0, 0], passive: true, home: 0.5079, friction: {viscous: 0.05}}
      - {name: u3b, axis: [0, 1, 0], passive: true, home: 0.2930,
         inertia: {mass: 0.8, com: [0.0, 0.0, 0.4], inertia_com: [0.043, 0.0, 0.0, 0.043, 0.0, 0.0002]}}
  - name: leg4
    platform: [-0.1932, -0.0518, 0.0]          # anchor on the platform, platform frame (m)
    attach: [0.0, 0.0, 0.8]                            # end of the strut, strut frame
    joints:
      - {name: s4, type: prismatic, origin: {xyz: [-0.4243, -0.4243, 0.0]}, axis: [0, 0, 1], home: 0.2,
         limits: {position: [0.0, 0.4], velocity: 1.5, acceleration: 15.0, torque: 600.0},
         inertia: {mass: 2.5, com: [0.0, 0.0, 0.0], inertia_com: [0.004, 0.0, 0.0, 0.004, 0.0, 0.004]},
         friction: {viscous: 40.0, coulomb: 15.0}}
      - {name: u4a, axis: [1, 0, 0], passive: true, home: -0.5079, friction: {viscous: 0.05}}
      - {name: u4b, axis: [0, 1, 0], passive: true, home: 0.2930,
         inertia: {mass: 0.8, com: [0.0, 0.0, 0.4], inertia_com: [0.043, 0.0, 0.0, 0.043, 0.0, 0.0002]}}
  - name: leg5
    platform: [0.0518, -0.1932, 0.0]          # anchor on the platform, platform frame (m)
    attach: [0.0, 0.0, 0.8]                            # end of the strut, strut frame
    joints:
      - {name: s5, type: prismatic, origin: {xyz: [-0.1553, -0.5796, 0.0]}, axis: [0, 0, 1], home: 0.2,
         limits: {position: [0.0, 0.4], velocity: 1.5, acceleration: 15.0, torque: 600.0},
         inertia: {mass: 2.5, com: [0.0, 0.0, 0.0], inertia_com: [0.004, 0.0, 0.0, 0.004, 0.0, 0.004]},
         friction: {viscous: 40.0, coulomb: 15.0}}
      - {name: u5a, axis: [1, 0, 0], passive: true, home: -0.5236, friction: {viscous: 0.05}}
      - {name: u5b, axis: [0, 1, 0], passive: true, home: 0.2618,
         inertia: {mass: 0.8, com: [0.0, 0.0, 0.4], inertia_com: [0.043, 0.0, 0.0, 0.043, 0.0, 0.0002]}}
  - name: leg6
    platform: [0.1414, -0.1414, 0.0]          # anchor on the platform, platform frame (m)
    attach: [0.0, 0.0, 0.8]                            # end of the strut, strut frame
    joints:
      - {name: s6, type: prismatic, origin: {xyz: [0.5796, -0.1553, 0.0]}, axis: [0, 0, 1], home: 0.2,
         limits: {position: [0.0, 0.4], velocity: 1.5, acceleration: 15.0, torque: 600.0},
         inertia: {mass: 2.5, com: [0.0, 0.0, 0.0], inertia_com: [0.004, 0.0, 0.0, 0.004, 0.0, 0.004]},
         friction: {viscous: 40.0, coulomb: 15.0}}
      - {name: u6a, axis: [1, 0, 0], passive: true, home: -0.0207, friction: {viscous: 0.05}}
      - {name: u6b, axis: [0, 1, 0], passive: true, home: -0.5796,
         inertia: {mass: 0.8, com: [0.0, 0.0, 0.4], inertia_com: [0.043, 0.0, 0.0, 0.043, 0.0, 0.0002]}}
