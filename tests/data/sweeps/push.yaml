# 2 short runs of Talos standing (tests/test_sweep.py): a small push it stands, a hard one that makes a sole slide.
base: {experiment: push}
set: {duration: 0.3, push.at: 0.05, push.direction: 90}
axes:
  push.impulse: [2, 40]
