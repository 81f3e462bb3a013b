# Joint-space trajectory tracking (eqs. 15-17): every joint follows a minimum-jerk move from the rest
# posture in 2 s; with A = I the law is inverse dynamics (eq. 18) whatever the metric.
robot: panda
metric: I
stack:
  - - {name: joints, type: joint_trajectory, kp: 100, kd: 20,
       target: {type: minimum_jerk, start: rest, goal: [0.5, -0.5, 0.3, -2.0, 0.2, 1.8, 0.5], duration: 2.0}}
