base: {stack: panda_eight_M-1}
set:
  duration: 0.5
  mass: 2.0
axes:
  metric: [M^-1, I]
