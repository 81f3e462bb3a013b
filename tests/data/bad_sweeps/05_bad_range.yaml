base: {stack: panda_eight_M-1}
axes:
  model_error: {from: 0.4, to: 0.0, step: 0.1}
