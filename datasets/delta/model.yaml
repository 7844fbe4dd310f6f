# Delta robot (Clavel's parallel pick-and-place robot): three actuated arms on the base, each driving
# a forearm that meets the translating platform. Written as a platform with three translation
# coordinates and three legs. Each forearm (a parallelogram of two rods on the real robot) is
# modelled as one rod with a two-axis joint at the elbow and a ball joint at the platform, which
# moves the platform like the parallelograms do (translation only). Numbers are [EST] (README.md).
name: Delta
description: Delta robot, base radius 0.2 m, platform radius 0.05 m, arms 0.3 m, forearms 0.7 m
gravity: [0.0, 0.0, -9.81]
platform:
  coordinates: [x, y, z]                  # the platform only translates
  home: {z: -0.7088}                       # m, below the base: arms 0.5 rad below horizontal
  inertia: {mass: 0.35, com: [0.0, 0.0, 0.0], inertia_com: [0.0002, 0.0, 0.0, 0.0002, 0.0, 0.0004]}
legs:
  - name: leg1
    platform: [0.0500, 0.0000, 0.0]       # ball joint on the platform (platform frame, m)
    attach: [0.0, 0.0, -0.7]                   # far end of the forearm
    joints:
      - {name: arm1, origin: {xyz: [0.2000, 0.0000, 0.0], rpy: [0.0, 0.0, 0.000000]}, axis: [0, 1, 0], home: 0.5,
         limits: {position: [-0.6, 1.5], velocity: 8.0, acceleration: 150.0, torque: 60.0},
         inertia: {mass: 0.5, com: [0.15, 0.0, 0.0], inertia_com: [0.0001, 0.0, 0.0, 0.00375, 0.0, 0.00375]},
         drive: {gear_ratio: 30.0, rotor_inertia: 0.05}, friction: {viscous: 0.15, coulomb: 0.4}}
      - {name: elbow1a, origin: {xyz: [0.3, 0.0, 0.0]}, axis: [0, 1, 0], passive: true, home: 0.1315, massless: true,
         friction: {viscous: 0.002}}
      - {name: elbow1b, axis: [1, 0, 0], passive: true, home: 0.0,
         inertia: {mass: 0.2, com: [0.0, 0.0, -0.35], inertia_com: [0.00817, 0.0, 0.0, 0.00817, 0.0, 0.00005]}}
  - name: leg2
    platform: [-0.0250, 0.0433, 0.0]       # ball joint on the platform (platform frame, m)
    attach: [0.0, 0.0, -0.7]                   # far end of the forearm
    joints:
      - {name: arm2, origin: {xyz: [-0.1000, 0.1732, 0.0], rpy: [0.0, 0.0, 2.094395]}, axis: [0, 1, 0], home: 0.5,
         limits: {position: [-0.6, 1.5], velocity: 8.0, acceleration: 150.0, torque: 60.0},
         inertia: {mass: 0.5, com: [0.15, 0.0, 0.0], inertia_com: [0.0001, 0.0, 0.0, 0.00375, 0.0, 0.00375]},
         drive: {gear_ratio: 30.0, rotor_inertia: 0.05}, friction: {viscous: 0.15, coulomb: 0.4}}
      - {name: elbow2a, origin: {xyz: [0.3, 0.0, 0.0]}, axis: [0, 1, 0], passive: true, home: 0.1315, massless: true,
         friction: {viscous: 0.002}}
      - {name: elbow2b, axis: [1, 0, 0], passive: true, home: 0.0,
         inertia: {mass: 0.2, com: [0.0, 0.0, -0.35], inertia_com: [0.00817, 0.0, 0.0, 0.00817, 0.0, 0.00005]}}
  - name: leg3
    platform: [-0.0250, -0.0433, 0.0]       # ball joint on the platform (platform frame, m)
    attach: [0.0, 0.0, -0.7]                   # far end of the forearm
    joints:
      - {name: arm3, origin: {xyz: [-0.1000, -0.1732, 0.0], rpy: [0.0, 0.0, 4.188790]}, axis: [0, 1, 0], home: 0.5,
         limits: {position: [-0.6, 1.5], velocity: 8.0, acceleration: 150.0, torque: 60.0},
         inertia: {mass: 0.5, com: [0.15, 0.0, 0.0], inertia_com: [0.0001, 0.0, 0.0, 0.00375, 0.0, 0.00375]},
         drive: {gear_ratio: 30.0, rotor_inertia: 0.05}, friction: {viscous: 0.15, coulomb: 0.4}}
      - {name: elbow3a, origin: {xyz: [0.3, 0.0, 0.0]}, axis: [0, 1, 0], passive: true, home: 0.1315, massless: true,
         friction: {viscous: 0.002}}
      - {name: elbow3b, axis: [1, 0, 0], passive: true, home: 0.0,
         inertia: {mass: 0.2, com: [0.0, 0.0, -0.35], inertia_com: [0.00817, 0.0, 0.0, 0.00817, 0.0, 0.00005]}}
