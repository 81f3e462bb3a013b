# How hard a push does Example 2 survive, by direction, under each cascade? Talos balancing with the CoM
# swaying (tasks/talos_balance.yaml: balance > gait > rest posture), pushed on the pelvis 0.5 s after the
# start (an impulse spread over 10 ms), then 2.5 s more; 2 cascades x 8 directions x 10 impulses = 160 runs.
#   wbc sweep sweeps/push_map.yaml --out push_map [--engine ray --address HEAD:6379]
#   wbc sweep report push_map               # survival maps: direction x impulse, one per cascade
# As in 'wbc experiment push', a sole that lifts or slides 5 mm, or the base 10 cm down, ends a run; a run
# that reaches its end survived (wbc.sweep.bases).
description: Example 2 pushed on the pelvis, by direction and impulse, under both cascades
base: {experiment: push, stack: talos_balance}
axes:
  cascade: [lexicographic, gauss]
  push.direction: {from: 0, to: 315, step: 45}
  push.impulse: {from: 3, to: 30, step: 3}
