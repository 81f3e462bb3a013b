# expect: rate .*must be > 0, got 0
robot: panda
rate: 0
stack:
  - - {type: posture, kp: 1, kd: 1}
