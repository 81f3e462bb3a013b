# expect: stack\[0\]\[0\]\.kp .*gains must be finite numbers >= 0, got -5
robot: panda
stack:
  - - {type: frame_position, frame: panda_hand, kp: -5, kd: 1}
