# Example 2 of the paper on Talos with the metric M^-1 (S M^-1 S^T on the torques): as talos_balance, plus a
# contact-force regularisation in the posture level (weight 1e-4, toward each foot's static share). Without it
# the soles creep 1.1-1.2 mm over the 10 s (0.14 mm with it); before the cascade's tie-break QP it fell at 0.65 s.
# Both soles in 6D contact. Level 0 "balance": the pelvis upright and the CoM height held.
# Level 1 "gait": the CoM sways 5 cm to either side at 0.5 Hz (faded in over 1 s from rest).
# Level 2: the rest posture, at acceleration level. The joint space compensates gravity with the
# contacts carrying the static share (see wbc/floating.py). The centre of pressure is kept inside
# 0.08 x 0.04 m half-lengths, a margin inside the 0.1 x 0.05 m sole. Runs 10 s on MuJoCo:
#   wbc run talos_balance_M-1 --plant mujoco --duration 10
robot: talos
metric: M^-1
solver: daqp
cascade: lexicographic
rate: 1000
joint_space: {type: gravity_compensation}
limits: {torque: true, joints: true}
contacts:
  - {name: left_foot, type: contact_6d, frame: left_sole_link, lx: 0.08, ly: 0.04, mu: 0.7, f_min: 5.0}
  - {name: right_foot, type: contact_6d, frame: right_sole_link, lx: 0.08, ly: 0.04, mu: 0.7, f_min: 5.0}
stack:
  - - {name: com_height, type: com, axes: z, kp: 50, kd: 14, target: initial}
    - {name: upright, type: frame_orientation, frame: base_link, kp: 50, kd: 14, target: initial}
  - - name: sway
      type: com
      axes: xy
      kp: 50
      kd: 14
      target: {type: sinusoid, center: initial, amplitude: [0.0, 0.05, 0.0], frequency: 0.5, fade_in: 1.0}
  - - {name: posture, type: posture, kp: 10, kd: 6.3, target: rest}
    - {name: left_force, type: contact_force, contact: left_foot, target: static, weight: 1e-4}
    - {name: right_force, type: contact_force, contact: right_foot, target: static, weight: 1e-4}
