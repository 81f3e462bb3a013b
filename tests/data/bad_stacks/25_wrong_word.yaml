# expect: stack\[0\]\[0\]\.target .*the word for this target is 'initial', not 'rest'
robot: panda
stack:
  - - {type: frame_position, frame: panda_hand, kp: 1, kd: 1, target: rest}
