# The balance stack of talos_stand on the Unitree G1 (floating base, both soles in 6D contact): level 0
# holds the centre of mass and the pelvis pose where they start; the joint space pulls to the rest posture
# with C + G compensation; metric 'torque' (diag of effort limits^-2), torque limits. The soles are the
# robot file's sole frames (MuJoCo boxes 0.17 x 0.05 m); the centre of pressure keeps 1.5 cm / 0.5 cm
# inside them. The QP backend that finds active sets is DAQP (an active-set solver): on G1 (light wrists,
# 5 N m wrist limits, no armature in the URDF) proxsuite's iterations stall where the limits bind.
# Stands on MuJoCo:
#   wbc run g1_balance --plant mujoco --duration 5
robot: g1
metric: torque
solver: daqp
cascade: gauss
rate: 1000
joint_space: {type: rest_posture, kp: 100, kd: 20, compensate: true}
limits: {torque: true, joints: true}
contacts:
  - {name: left_foot, type: contact_6d, frame: left_sole_link, lx: 0.07, ly: 0.02, mu: 0.7, f_min: 5.0}
  - {name: right_foot, type: contact_6d, frame: right_sole_link, lx: 0.07, ly: 0.02, mu: 0.7, f_min: 5.0}
stack:
  - - {name: com, type: com, kp: 50, kd: 14, target: initial}
    - {name: pelvis, type: frame_pose, frame: pelvis, kp: 50, kd: 14, target: {position: initial, rotation: initial}}
