base: {stack: panda_eight_M-1}
axes:
  model_error: {from: 0.0, to: 0.4}
