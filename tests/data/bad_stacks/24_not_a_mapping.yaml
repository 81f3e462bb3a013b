# expect: must be a mapping with keys 'robot', 'metric'
- robot
- panda
