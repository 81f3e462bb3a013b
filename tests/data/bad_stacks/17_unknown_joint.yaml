# expect: stack\[0\]\[0\]\.joints .*joint 'elbow' not found; the robot has joints: .*'panda_joint4'
robot: panda
stack:
  - - {type: posture, joints: [elbow], kp: 1, kd: 1}
