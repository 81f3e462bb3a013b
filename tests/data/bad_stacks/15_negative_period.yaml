# expect: stack\[0\]\[0\]\.target\.period .*must be > 0, got -8
robot: panda
stack:
  - - {type: frame_position, frame: panda_hand, kp: 1, kd: 1,
       target: {type: figure_eight, center: initial, width: 0.2, height: 0.1, period: -8}}
