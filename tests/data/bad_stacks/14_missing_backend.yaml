# expect: solver .*qpsolvers backend 'nosuch' is not installed.*pip install
robot: panda
solver: qpsolvers:nosuch
stack:
  - - {type: posture, kp: 1, kd: 1}
