# expect: cascade .*unknown cascade 'strict'; valid choices are 'gauss', 'lexicographic'
robot: panda
cascade: strict
stack:
  - - {type: posture, kp: 1, kd: 1}
