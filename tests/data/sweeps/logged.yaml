# 2 very short runs whose full logs are kept (tests/test_sweep.py).
base: {stack: panda_eight_M-1}
set: {duration: 0.1}
axes:
  metric: [M^-1, I]
record: {log: true, format: csv}
