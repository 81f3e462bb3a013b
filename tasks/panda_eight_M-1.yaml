# Sect. 4 of the paper on the panda: the hand tracks a vertical figure-eight (8 s per cycle) with
# Khatib's operational-space law (N = M^-1, eq. 30), rest-posture PD and C + G compensation in joint space.
robot: panda
metric: M^-1
solver: daqp
cascade: gauss
rate: 1000
joint_space: {type: rest_posture, kp: 10, kd: 6, compensate: true}
limits: {torque: true, joints: true}
stack:
  - - {name: hand, type: frame_position, frame: panda_hand, kp: 400, kd: 40,
       target: {type: figure_eight, center: initial, width: 0.2, height: 0.1, plane: yz, period: 8.0}}
