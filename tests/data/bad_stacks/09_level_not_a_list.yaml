# expect: stack\[0\] .*a level must be a non-empty list of tasks
robot: panda
stack:
  - {type: posture, kp: 1, kd: 1}
