# expect: solver .*unknown solver 'gurobi'; valid solvers are: 'oracle', 'proxsuite'
robot: panda
solver: gurobi
stack:
  - - {type: posture, kp: 1, kd: 1}
