# expect: stack\[0\]\[0\]\.target .*a mapping with a type in 'constant', 'sinusoid'
robot: panda
stack:
  - - {type: frame_position, frame: panda_hand, kp: 1, kd: 1, target: {type: circle, radius: 0.1}}
