# Unitree G1, 29 DOF (example-robot-data g1_29dof_rev_1_0, no hands) on a free-flyer base. No SRDF: the
# rest posture is a standing one by joint name, knees slightly bent (hip pitch + knee + ankle pitch = 0,
# so the soles stay flat under a level pelvis), arms down, elbows bent; the base height puts the soles
# on the floor z = 0.
name: g1
description: Unitree G1 humanoid, floating base, 29 actuated joints
urdf: g1_description/urdf/g1_29dof_rev_1_0.urdf
base: floating
# the sole frames: the foot's four collision spheres (radius 5 mm) sit at x in [-0.05, 0.12], y = +-0.025
# (heel) and +-0.03 (toe), z = -0.03 in the ankle roll link; the sole is their bottom plane z = -0.035
frames:
  left_sole_link: {parent: left_ankle_roll_link, translation: [0.035, 0.0, -0.035]}
  right_sole_link: {parent: right_ankle_roll_link, translation: [0.035, 0.0, -0.035]}
feet: [left_sole_link, right_sole_link]
# MuJoCo's foot boxes (hx, hy, hz) [m]: the rectangle of the sphere centres, the heel's width
contact_boxes:
  left_sole_link: [0.085, 0.025, 0.005]
  right_sole_link: [0.085, 0.025, 0.005]
q_rest:
  root_joint: [0.0, 0.0, 0.7791744833, 0.0, 0.0, 0.0, 1.0]   # soles at z = 0
  left_hip_pitch_joint: -0.2
  left_knee_joint: 0.4
  left_ankle_pitch_joint: -0.2
  right_hip_pitch_joint: -0.2
  right_knee_joint: 0.4
  right_ankle_pitch_joint: -0.2
  left_shoulder_roll_joint: 0.2
  left_elbow_joint: 1.2
  right_shoulder_roll_joint: -0.2
  right_elbow_joint: 1.2
end_effector: left_rubber_hand
