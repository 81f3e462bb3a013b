# The left arm of Talos (example-robot-data talos_reduced), everything else locked at half-sitting:
# 7 DOF, fixed base, 3 shoulder + 1 elbow + 3 wrist joints like the paper's Sarcos Master Arm.
name: talos_arm
description: Talos left arm, 7 DOF (3 shoulder, 1 elbow, 3 wrist), rest of the body locked
urdf: talos_data/robots/talos_reduced.urdf
srdf: talos_data/srdf/talos.srdf
reference: half_sitting
base: fixed
joints: [arm_left_1_joint, arm_left_2_joint, arm_left_3_joint, arm_left_4_joint,
         arm_left_5_joint, arm_left_6_joint, arm_left_7_joint]
q_rest: {arm_left_1_joint: 0.25847, arm_left_2_joint: 0.173046, arm_left_3_joint: -0.0002,
         arm_left_4_joint: -0.8, arm_left_5_joint: 0.0, arm_left_6_joint: 0.0, arm_left_7_joint: 0.1}
end_effector: gripper_left_base_link
# the motors' reflected inertia from the SRDF's rotor_params (1e-5 kg m^2 x gear 100^2 = 0.1 kg m^2 per joint):
# without it the joint-space inertia spans three decades and the N = I law drives the task with the light wrist
armature: srdf
