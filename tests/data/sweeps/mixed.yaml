# 8 short runs of the panda's figure eight, 2 of which raise and 2 diverge (tests/test_sweep.py):
# the oracle cannot honour torque limits (it raises), and kp = 1e7 without limits is unstable at 1 kHz.
description: a small sweep whose failing runs are rows
base: {stack: panda_eight_M-1}
set: {duration: 0.3}
axes:
  solver: [proxsuite, oracle]
  gains:
    - {stack.0.hand.kp: 400, limits.torque: true, limits.joints: true}
    - {stack.0.hand.kp: 1.0e7, limits.torque: false, limits.joints: false}
  model_error: [0.0, 0.2]
