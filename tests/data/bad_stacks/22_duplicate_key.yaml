# expect: stack\[0\]\[0\]\.kp \(line 4\): duplicate key 'kp'
robot: panda
stack:
  - - {type: posture, kp: 1, kp: 2, kd: 1}
