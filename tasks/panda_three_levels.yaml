# Three strict levels on the panda, lexicographic: the hand position first, then the hand orientation held
# as it starts, then the shoulder yaw (joint 1: the elbow "swivel", the one motion the hand pose leaves
# free); whatever freedom is left goes to the rest posture (N = M^-1).
robot: panda
metric: M^-1
cascade: lexicographic
joint_space: {type: rest_posture, kp: 10, kd: 6, compensate: true}
limits: {torque: true, joints: true}
stack:
  - - {name: hand, type: frame_position, frame: panda_hand, kp: 300, kd: 35,
       target: {type: sinusoid, center: initial, amplitude: [0.0, 0.1, 0.05], frequency: 0.25}}
  - - {name: point_down, type: frame_orientation, frame: panda_hand, kp: 100, kd: 20, target: initial}
  - - {name: swivel, type: posture, joints: [panda_joint1], kp: 20, kd: 9, target: [0.3]}
