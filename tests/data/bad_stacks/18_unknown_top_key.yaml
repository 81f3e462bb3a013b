# expect: solvr .*unknown key 'solvr'; valid keys are 'robot', 'metric'
robot: panda
solvr: osqp
stack:
  - - {type: posture, kp: 1, kd: 1}
