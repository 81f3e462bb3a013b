# expect: stack\[0\]\[0\]\.target .*orthonormal
robot: panda
stack:
  - - {type: frame_orientation, frame: panda_hand, kp: 1, kd: 1, target: [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}
