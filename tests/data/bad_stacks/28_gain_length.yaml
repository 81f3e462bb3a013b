# expect: stack\[0\]\[0\]\.kd .*a list of 3 numbers, got 2
robot: panda
stack:
  - - {type: frame_position, frame: panda_hand, kp: 1, kd: [1, 2]}
