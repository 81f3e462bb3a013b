# expect: stack\[0\]\[0\]\.weight .*must be > 0, got 0
robot: panda
stack:
  - - {type: posture, kp: 1, kd: 1, weight: 0}
