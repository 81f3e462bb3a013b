base: {stack: panda_eight_M-1}
axes:
  stack.0.hand.kpp: [100, 200]
