# expect: metric .*unknown metric 'M\^-3'; valid metrics are 'M\^-2', 'M\^-1', 'I', 'torque'
robot: panda
metric: M^-3
stack:
  - - {type: posture, kp: 1, kd: 1}
