# expect: stack\[0\]\[0\]\.frame .*frame 'panda_palm' not found; the robot has frames: .*'panda_hand'
robot: panda
stack:
  - - {type: frame_position, frame: panda_palm, kp: 1, kd: 1}
