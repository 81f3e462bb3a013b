base: {stack: panda_eight_M-1}
axes:
  metric: [M^-1]
  cascade: []
