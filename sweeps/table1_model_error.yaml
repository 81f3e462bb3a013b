# The paper's claim about Table 1, "more accurate model parameters would reduce the difference", as a
# curve: the three laws (N = M^-2, M^-1, I; eqs. 29-31) at both speeds, under 0-40 % mass and inertia
# error of the plant, 50 seeded error draws per level (3 x 2 x 5 x 50 = 1500 runs).
#   wbc sweep sweeps/table1_model_error.yaml --out table1_model_error [--engine ray --address HEAD:6379]
#   wbc sweep report table1_model_error     # box plots of the hand's RMS error per metric and error level
# The base is Table 1's run as 'wbc experiment table1' makes it (wbc.sweep.bases): the Talos arm's hand on
# the 0.1 x 0.1 m figure eight, 0.1 kg m^2 armature, friction 0.5 N m s/rad, each run starting on the path;
# two cycles per run, the RMS over the whole run. At 0 % error the 50 seeds draw the same (perfect)
# masses: those 50 runs are one run 50 times.
description: Table 1's three laws at both speeds, against the plant's model error (50 draws per level)
base: {experiment: table1}
axes:
  metric: [M^-2, M^-1, I]
  speed:
    - {stack.0.hand.target.period: 8.0, duration: 16.0}
    - {stack.0.hand.target.period: 4.0, duration: 8.0}
  model_error: {from: 0.0, to: 0.4, step: 0.1}
  seed: {from: 0, to: 49}
