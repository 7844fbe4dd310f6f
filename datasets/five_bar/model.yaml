# Planar five-bar linkage (2 actuated base joints, 2 passive elbows, one loop at the tip) -- a
# parallel-robot test case for ident; geometry and masses are [EST] round numbers (README.md).
# Kinematics: modified DH (Khalil-Kleinfinger); the mechanism moves in the base xy plane, gravity
# along -y (a vertical linkage). The tree: crank 1 - distal 1 and crank 2 - distal 2 from the base;
# the loop closes at the tip, where the two distal links meet (a planar point closure).
name: five-bar
description: planar five-bar linkage, cranks 0.2 m, distal links 0.3 m, base joints 0.15 m apart
gravity: [0.0, -9.81, 0.0]
joints:
  - name: crank1
    antecedent: base
    type: revolute
    alpha: 0.0
    d: 0.0
    theta: 0.0
    r: 0.0
    home: 2.3533                  # rad: tip at (0.075, 0.35) m, elbow 1 to the left
    limits: {position: [1.2, 3.4], velocity: 4.0, acceleration: 40.0, torque: 20.0}
    inertia: {mass: 0.6, com: [0.1, 0.0, 0.0], inertia_com: [0.0001, 0.0, 0.0, 0.0021, 0.0, 0.0021]}
    friction: {viscous: 0.02, coulomb: 0.05}
    drive: {rotor_inertia: 0.002}
  - name: distal1
    antecedent: crank1
    type: revolute
    alpha: 0.0
    d: 0.2
    theta: 0.0
    r: 0.0
    passive: true
    home: -1.5864
    inertia: {mass: 0.4, com: [0.15, 0.0, 0.0], inertia_com: [0.00005, 0.0, 0.0, 0.003, 0.0, 0.003]}
    friction: {viscous: 0.005}
  - name: crank2
    antecedent: base
    type: revolute
    alpha: 0.0
    d: 0.15
    theta: 0.0
    r: 0.0
    home: 0.7883
    limits: {position: [-0.3, 1.9], velocity: 4.0, acceleration: 40.0, torque: 20.0}
    inertia: {mass: 0.6, com: [0.1, 0.0, 0.0], inertia_com: [0.0001, 0.0, 0.0, 0.0021, 0.0, 0.0021]}
    friction: {viscous: 0.02, coulomb: 0.05}
    drive: {rotor_inertia: 0.002}
  - name: distal2
    antecedent: crank2
    type: revolute
    alpha: 0.0
    d: 0.2
    theta: 0.0
    r: 0.0
    passive: true
    home: 1.5864
    inertia: {mass: 0.4, com: [0.15, 0.0, 0.0], inertia_com: [0.00005, 0.0, 0.0, 0.003, 0.0, 0.003]}
    friction: {viscous: 0.005}
loops:
  - name: tip
    type: planar                  # the tips coincide in the xy plane of distal 1's frame
    a: {joint: distal1, xyz: [0.3, 0.0, 0.0]}
    b: {joint: distal2, xyz: [0.3, 0.0, 0.0]}
