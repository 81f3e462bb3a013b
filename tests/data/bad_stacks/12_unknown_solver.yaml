# expect: solver .*unknown solver 'gurobi'; valid solvers are: 'oracle', 'daqp', 'proxsuite'
robot: panda
solver: gurobi
stack:
  - - {type: posture, kp: 1, kd: 1}
