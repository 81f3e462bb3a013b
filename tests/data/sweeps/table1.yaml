# Table 1's six runs (three laws, two speeds) shortened to 1 s, as 'wbc experiment table1 --quick' runs them
# (tests/test_sweep.py): 20 % model error, seed 0, 0.5 N m s/rad friction, 0.1 kg m^2 armature.
base: {experiment: table1}
set: {duration: 1.0}
axes:
  metric: [M^-2, M^-1, I]
  stack.0.hand.target.period: [8.0, 4.0]
