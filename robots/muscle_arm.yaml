# A planar two-link arm moved by six muscles instead of joint motors (the paper's Sect. 3.1.2, eqs. 19-22):
# M qdd + C + G = D f, f the muscle forces [N], 0 <= f <= f_max (a muscle pulls, never pushes), D the constant
# moment arms [m] (> 0 flexes the joint: raises the link; < 0 extends it). One antagonistic pair per joint, as
# in eq. (20), and one biarticular pair crossing both joints. The links and their inertias are in
# muscle_arm.urdf (vertical x-z plane, gravity acting; upper arm 0.30 m, 2.0 kg; forearm 0.30 m, 1.5 kg).
name: muscle_arm
description: planar 2-DOF arm, 6 muscles (two antagonistic pairs, one biarticular pair), constant moment arms
urdf: muscle_arm.urdf
base: fixed
q_rest: {shoulder: 0.5, elbow: 0.8}
end_effector: hand
muscles:
  - {name: shoulder_flexor, f_max: 900, moment_arms: {shoulder: 0.04}}
  - {name: shoulder_extensor, f_max: 700, moment_arms: {shoulder: -0.04}}
  - {name: elbow_flexor, f_max: 700, moment_arms: {elbow: 0.03}}
  - {name: elbow_extensor, f_max: 600, moment_arms: {elbow: -0.03}}
  - {name: biarticular_flexor, f_max: 500, moment_arms: {shoulder: 0.025, elbow: 0.025}}
  - {name: biarticular_extensor, f_max: 400, moment_arms: {shoulder: -0.025, elbow: -0.025}}
