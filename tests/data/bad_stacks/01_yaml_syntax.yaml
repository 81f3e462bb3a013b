# expect: not valid YAML: expected ',' or '}'.*flow mapping that starts on line 3
robot: panda
stack: [[{type: frame_position, frame: panda_hand

