# Compliance (impedance, eqs. 33-38): the panda holds its hand's pose as a mass-spring-damper,
# M_d (xdd - xdd_d) + D_d (xd - xd_d) + P_d (x - x_d) = f_ext, the measured wrench at the hand in the model
# (eq. 32). N = M^-1, eq. (38): dynamically consistent, the push does not move the null space.
# Pushes of 20 N for 1 s along x, y, then z; the hand gives way by F / P_d (6.7, 5, 4 cm) and comes back.
# Measured (examples/compliance.py, MuJoCo): stiffness 1.0013 / 1.0004 / 1.0002 P_d along x / y / z, back within
# 0.05 mm 1 s after each release; the null space moves by 0.040 rad at most (M^-2: 0.91 rad).
robot: panda
metric: M^-1
solver: daqp
cascade: gauss
rate: 1000
joint_space: {type: rest_posture, kp: 10, kd: 6, compensate: true}
limits: {torque: true, joints: true}
stack:
  - - {name: hand, type: impedance, frame: panda_hand, mass: [2.0, 2.0, 2.0, 0.05, 0.05, 0.05],
       damping: [49.0, 56.6, 63.2, 2.45, 2.45, 2.45], stiffness: [300, 400, 500, 30, 30, 30],
       target: {position: initial, rotation: initial}}
simulation:
  plant: mujoco
  pushes:
    - {frame: panda_hand, force: [20, 0, 0], t: 1.0, duration: 1.0}
    - {frame: panda_hand, force: [0, 20, 0], t: 3.0, duration: 1.0}
    - {frame: panda_hand, force: [0, 0, 20], t: 5.0, duration: 1.0}
