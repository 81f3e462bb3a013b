# expect: stack\[0\]\[0\]\.type \(line 4\): unknown task type 'frame_positon'; valid types are 'frame_position'
robot: panda
stack:
  - - {type: frame_positon, frame: panda_hand, kp: 1, kd: 1}
