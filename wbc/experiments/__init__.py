"""Reproductions of the paper's experiments.

- :mod:`wbc.experiments.table1`: Sect. 4, Table 1 and Figs. 3-5 (figure-eight, three metrics,
  two speeds, imperfect model), on the command line ``wbc experiment table1``;
- :mod:`wbc.experiments.mink_baseline`: the kinematic baseline of that table (mink
  differential IK, then joint-space inverse dynamics, eq. 18).

Importing this package imports neither mujoco, mink nor matplotlib.
"""
