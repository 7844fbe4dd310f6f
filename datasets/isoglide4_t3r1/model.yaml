# Isoglide-4 T3R1-like parallel machine (seed 001, sec. IV, eq. 2-4, Table I): a platform with three
# translations and one rotation (about y) driven by four linear actuators. Legs 1 and 2: horizontal
# actuators along x and y, each followed by an arm and a forearm turning about axes parallel to the
# actuator (in vertical planes: gravity acts on them, eq. 4); legs 3 and 4: vertical actuators whose
# arms turn in horizontal planes (gravity acts on the actuator only, with gravity compensators
# Mcomp3, Mcomp4). The forearm tips meet the platform at ball joints. X = q1, Y = q2 (decoupled,
# as on the isotropic Isoglide), Z and the rotation from the two vertical actuators. Geometry and
# values are [EST]; masses and inertias follow the CAD column of Table I where the parameter is
# defined alike (README.md).
name: Isoglide-4 T3R1 (like)
description: 4-DOF parallel machine, 3 translations + 1 rotation, four linear actuators (seed 001)
gravity: [0.0, 0.0, -9.81]
platform:
  coordinates: [x, y, z, pitch]           # pitch = theta, the rotation about y (seed 001 eq. 2)
  home: {z: 0.5}
  # Table I: Mt = 45.011 kg, MP XP = 2.059 kg m (COM 0.0457 m along x), YYP = 0.411 kg m^2
  inertia: {mass: 45.011, com: [0.04574, 0.0, 0.0], inertia_com: [0.5, 0.0, 0.0, 0.3168, 0.0, 0.6]}
legs:
  - name: leg1
    platform: [0, -0.2, 0]             # ball joint on the platform (platform frame, m)
    attach: [0, 0.4, 0]                 # forearm tip
    joints:
      - {name: q11, type: prismatic, origin: {xyz: [0, -1, 0.5]}, axis: [1, 0, 0], home: 0.0,
         limits: {position: [-0.3, 0.3], velocity: 1.0, acceleration: 10.0, torque: 3000.0},
         inertia: {mass: 31.438, com: [0.0, 0.0, 0.0], inertia_com: [0.3, 0.0, 0.0, 0.3, 0.0, 0.3]},
         friction: {viscous: 50.0, coulomb: 10.0}}
      - {name: q21, axis: [1, 0, 0], passive: true, home: 0.4214,
         inertia: {mass: 6.0, com: [0, 0.25, 0], inertia_com: [2.2085, 0.0, 0.0, 0.05, 0.0, 2.2085]}}
      - {name: q31, origin: {xyz: [0, 0.5, 0]}, axis: [1, 0, 0], passive: true, home: -0.9582,
         inertia: {mass: 8.234, com: [0, 0.392, 0], inertia_com: [0.5159, 0.0, 0.0, 0.05, 0.0, 0.5159]}}
  - name: leg2
    platform: [-0.2, 0, 0]             # ball joint on the platform (platform frame, m)
    attach: [0.4, 0, 0]                 # forearm tip
    joints:
      - {name: q12, type: prismatic, origin: {xyz: [-1, 0, 0.5]}, axis: [0, 1, 0], home: 0.0,
         limits: {position: [-0.3, 0.3], velocity: 1.0, acceleration: 10.0, torque: 3000.0},
         inertia: {mass: 31.438, com: [0.0, 0.0, 0.0], inertia_com: [0.3, 0.0, 0.0, 0.3, 0.0, 0.3]},
         friction: {viscous: 100.0, coulomb: 15.0}}
      - {name: q22, axis: [0, 1, 0], passive: true, home: -0.4214,
         inertia: {mass: 6.0, com: [0.25, 0, 0], inertia_com: [0.05, 0.0, 0.0, 2.2085, 0.0, 2.2085]}}
      - {name: q32, origin: {xyz: [0.5, 0, 0]}, axis: [0, 1, 0], passive: true, home: 0.9582,
         inertia: {mass: 8.234, com: [0.392, 0, 0], inertia_com: [0.05, 0.0, 0.0, 0.5159, 0.0, 0.5159]}}
  - name: leg3
    platform: [0.3, 0.2, 0]             # ball joint on the platform (platform frame, m)
    attach: [0, -0.4, 0]                 # forearm tip
    joints:
      - {name: q13, type: prismatic, origin: {xyz: [0.3, 1, 0.5]}, axis: [0, 0, 1], home: 0.0,
         compensator: {mass: 40.0},
         limits: {position: [-0.3, 0.3], velocity: 1.0, acceleration: 10.0, torque: 3000.0},
         inertia: {mass: 31.438, com: [0.0, 0.0, 0.0], inertia_com: [0.3, 0.0, 0.0, 0.3, 0.0, 0.3]},
         friction: {viscous: 60.0, coulomb: 15.0}}
      - {name: q23, axis: [0, 0, 1], passive: true, home: 0.4214,
         inertia: {mass: 6.0, com: [0, -0.25, 0], inertia_com: [2.2085, 0.0, 0.0, 0.05, 0.0, 2.2085]}}
      - {name: q33, origin: {xyz: [0, -0.5, 0]}, axis: [0, 0, 1], passive: true, home: -0.9582,
         inertia: {mass: 8.234, com: [0, -0.392, 0], inertia_com: [0.5159, 0.0, 0.0, 0.05, 0.0, 0.5159]}}
  - name: leg4
    platform: [-0.3, 0.2, 0]             # ball joint on the platform (platform frame, m)
    attach: [0, -0.4, 0]                 # forearm tip
    joints:
      - {name: q14, type: prismatic, origin: {xyz: [-0.3, 1, 0.5]}, axis: [0, 0, 1], home: 0.0,
         compensator: {mass: 40.0},
         limits: {position: [-0.3, 0.3], velocity: 1.0, acceleration: 10.0, torque: 3000.0},
         inertia: {mass: 31.438, com: [0.0, 0.0, 0.0], inertia_com: [0.3, 0.0, 0.0, 0.3, 0.0, 0.3]},
         friction: {viscous: 80.0, coulomb: 20.0}}
      - {name: q24, axis: [0, 0, 1], passive: true, home: -0.4214,
         inertia: {mass: 6.0, com: [0, -0.25, 0], inertia_com: [2.2085, 0.0, 0.0, 0.05, 0.0, 2.2085]}}
      - {name: q34, origin: {xyz: [0, -0.5, 0]}, axis: [0, 0, 1], passive: true, home: 0.9582,
         inertia: {mass: 8.234, com: [0, -0.392, 0], inertia_com: [0.5159, 0.0, 0.0, 0.05, 0.0, 0.5159]}}
