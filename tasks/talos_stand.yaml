# Talos standing (floating base, both soles in 6D contact), the balance level of Example 2 alone (the full
# Example 2 is talos_balance.yaml): level 0 holds the centre of mass and the pelvis pose where they start;
# the joint space pulls to the rest posture with C + G compensation. The metric is 'torque' (diag of effort
# limits^-2); the coupled M^-1 metric stands too (10 s on MuJoCo), at a 1.5x longer tick. Stands on MuJoCo:
#   wbc run talos_stand --plant mujoco --duration 10
robot: talos
metric: torque
solver: daqp
cascade: gauss
rate: 1000
joint_space: {type: rest_posture, kp: 100, kd: 20, compensate: true}
limits: {torque: true, joints: true}
contacts:
  - {name: left_foot, type: contact_6d, frame: left_sole_link, lx: 0.1, ly: 0.05, mu: 0.7, f_min: 5.0}
  - {name: right_foot, type: contact_6d, frame: right_sole_link, lx: 0.1, ly: 0.05, mu: 0.7, f_min: 5.0}
stack:
  - - {name: com, type: com, kp: 50, kd: 14, target: initial}
    - {name: pelvis, type: frame_pose, frame: base_link, kp: 50, kd: 14, target: {position: initial, rotation: initial}}
