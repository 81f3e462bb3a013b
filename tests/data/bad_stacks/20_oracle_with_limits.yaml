# expect: limits .*cannot express torque limits
robot: panda
solver: oracle
limits: {torque: true}
stack:
  - - {type: posture, kp: 1, kd: 1}
