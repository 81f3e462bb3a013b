# expect: stack .*must be a non-empty list of levels
robot: panda
stack: []
