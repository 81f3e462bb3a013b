# 12 short runs of the panda's figure eight: three metrics, two gains, two model errors (tests/test_sweep.py).
base: {stack: panda_eight_M-1}
set: {duration: 0.5, seed: 3}
axes:
  metric: [M^-2, M^-1, I]
  stack.0.hand.kp: [200, 400]
  model_error: {from: 0.0, to: 0.2, step: 0.2}
