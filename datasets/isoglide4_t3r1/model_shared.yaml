# Isoglide-4 T3R1-like machine of model.yaml with its four legs declared identical (seed 001, Table I:
# one set of leg parameters ZZR2, ZZR3, MXR3, M3, M4, MR1 for the four legs; per-leg friction and
# compensators). The same machine as model.yaml, link frames rewritten so that corresponding bodies
# of the four legs have the same parameters in their own frames: each leg's carriage frame is
# rotated (origin rpy) so that its actuator and its two revolute axes are the local z axis and its
# arm and forearm point along the local x axis at q = 0. Joint names, positions (homes) and the
# motion are those of model.yaml; only the link frames of the legs differ (README.md, "Shared legs").
name: Isoglide-4 T3R1 (like), shared legs
description: 4-DOF parallel machine of seed 001 whose four legs share their inertial parameters (Table I)
gravity: [0.0, 0.0, -9.81]
platform:
  coordinates: [x, y, z, pitch]           # pitch = theta, the rotation about y (seed 001 eq. 2)
  home: {z: 0.5}
  # Table I: Mt = 45.011 kg, MP XP = 2.059 kg m (COM 0.0457 m along x), YYP = 0.411 kg m^2
  inertia: {mass: 45.011, com: [0.04574, 0.0, 0.0], inertia_com: [0.5, 0.0, 0.0, 0.3168, 0.0, 0.6]}
share:
  - name: legs
    legs: [leg1, leg2, leg3, leg4]
    terms: [inertia]                      # seed 001 shares the bodies, not friction nor compensators
legs:
  - name: leg1                            # actuator along x; local x = base y, local z = base x
    platform: [0, -0.2, 0]
    attach: [0.4, 0, 0]
    joints:
      - {name: q11, type: prismatic, origin: {xyz: [0, -1, 0.5], rpy: [pi/2, 0, pi/2]}, axis: [0, 0, 1], home: 0.0,
         limits: {position: [-0.3, 0.3], velocity: 1.0, acceleration: 10.0, torque: 3000.0},
         inertia: {mass: 31.438, com: [0.0, 0.0, 0.0], inertia_com: [0.3, 0.0, 0.0, 0.3, 0.0, 0.3]},
         friction: {viscous: 50.0, coulomb: 10.0}}
      - {name: q21, axis: [0, 0, 1], passive: true, home: 0.4214,
         inertia: {mass: 6.0, com: [0.25, 0, 0], inertia_com: [0.05, 0.0, 0.0, 2.2085, 0.0, 2.2085]}}
      - {name: q31, origin: {xyz: [0.5, 0, 0]}, axis: [0, 0, 1], passive: true, home: -0.9582,
         inertia: {mass: 8.234, com: [0.392, 0, 0], inertia_com: [0.05, 0.0, 0.0, 0.5159, 0.0, 0.5159]}}
  - name: leg2                            # actuator along y; local x = base x, local z = base y
    platform: [-0.2, 0, 0]
    attach: [0.4, 0, 0]
    joints:
      - {name: q12, type: prismatic, origin: {xyz: [-1, 0, 0.5], rpy: [-pi/2, 0, 0]}, axis: [0, 0, 1], home: 0.0,
         limits: {position: [-0.3, 0.3], velocity: 1.0, acceleration: 10.0, torque: 3000.0},
         inertia: {mass: 31.438, com: [0.0, 0.0, 0.0], inertia_com: [0.3, 0.0, 0.0, 0.3, 0.0, 0.3]},
         friction: {viscous: 100.0, coulomb: 15.0}}
      - {name: q22, axis: [0, 0, 1], passive: true, home: -0.4214,
         inertia: {mass: 6.0, com: [0.25, 0, 0], inertia_com: [0.05, 0.0, 0.0, 2.2085, 0.0, 2.2085]}}
      - {name: q32, origin: {xyz: [0.5, 0, 0]}, axis: [0, 0, 1], passive: true, home: 0.9582,
         inertia: {mass: 8.234, com: [0.392, 0, 0], inertia_com: [0.05, 0.0, 0.0, 0.5159, 0.0, 0.5159]}}
  - name: leg3                            # vertical actuator; local x = base -y, local z = base z
    platform: [0.3, 0.2, 0]
    attach: [0.4, 0, 0]
    joints:
      - {name: q13, type: prismatic, origin: {xyz: [0.3, 1, 0.5], rpy: [0, 0, -pi/2]}, axis: [0, 0, 1], home: 0.0,
         compensator: {mass: 40.0},
         limits: {position: [-0.3, 0.3], velocity: 1.0, acceleration: 10.0, torque: 3000.0},
         inertia: {mass: 31.438, com: [0.0, 0.0, 0.0], inertia_com: [0.3, 0.0, 0.0, 0.3, 0.0, 0.3]},
         friction: {viscous: 60.0, coulomb: 15.0}}
      - {name: q23, axis: [0, 0, 1], passive: true, home: 0.4214,
         inertia: {mass: 6.0, com: [0.25, 0, 0], inertia_com: [0.05, 0.0, 0.0, 2.2085, 0.0, 2.2085]}}
      - {name: q33, origin: {xyz: [0.5, 0, 0]}, axis: [0, 0, 1], passive: true, home: -0.9582,
         inertia: {mass: 8.234, com: [0.392, 0, 0], inertia_com: [0.05, 0.0, 0.0, 0.5159, 0.0, 0.5159]}}
  - name: leg4                            # vertical actuator; local x = base -y, local z = base z
    platform: [-0.3, 0.2, 0]
    attach: [0.4, 0, 0]
    joints:
      - {name: q14, type: prismatic, origin: {xyz: [-0.3, 1, 0.5], rpy: [0, 0, -pi/2]}, axis: [0, 0, 1], home: 0.0,
         compensator: {mass: 40.0},
         limits: {position: [-0.3, 0.3], velocity: 1.0, acceleration: 10.0, torque: 3000.0},
         inertia: {mass: 31.438, com: [0.0, 0.0, 0.0], inertia_com: [0.3, 0.0, 0.0, 0.3, 0.0, 0.3]},
         friction: {viscous: 80.0, coulomb: 20.0}}
      - {name: q24, axis: [0, 0, 1], passive: true, home: -0.4214,
         inertia: {mass: 6.0, com: [0.25, 0, 0], inertia_com: [0.05, 0.0, 0.0, 2.2085, 0.0, 2.2085]}}
      - {name: q34, origin: {xyz: [0.5, 0, 0]}, axis: [0, 0, 1], passive: true, home: 0.9582,
         inertia: {mass: 8.234, com: [0.392, 0, 0], inertia_com: [0.05, 0.0, 0.0, 0.5159, 0.0, 0.5159]}}
