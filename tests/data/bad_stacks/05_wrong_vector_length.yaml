# expect: stack\[0\]\[0\]\.target .*must have 3 values, got 2
robot: panda
stack:
  - - {type: frame_position, frame: panda_hand, kp: 1, kd: 1, target: [0.4, 0.0]}
