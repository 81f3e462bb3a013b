# expect: missing key 'stack'
robot: panda
metric: I
