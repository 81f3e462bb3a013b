# expect: robot .*unknown robot 'pandora'; shipped robots are: .*panda
robot: pandora
stack:
  - - {type: posture, kp: 1, kd: 1}
