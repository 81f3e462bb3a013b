# expect: stack\[0\]\[0\]\.gain .*unknown key 'gain'; valid keys are 'name', 'type'
robot: panda
stack:
  - - {type: posture, kp: 1, kd: 1, gain: 3}
