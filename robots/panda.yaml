# Franka Emika Panda from example-robot-data, the two finger joints locked: 7 DOF, fixed base.
name: panda
description: Franka Emika Panda, 7 DOF arm, fingers locked
urdf: panda_description/urdf/panda.urdf
base: fixed
joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
q_rest: {panda_joint1: 0.0, panda_joint2: -0.785, panda_joint3: 0.0, panda_joint4: -2.356,
         panda_joint5: 0.0, panda_joint6: 1.571, panda_joint7: 0.785}
end_effector: panda_hand
# a wiping pad at the fingertips, 10.34 cm beyond the flange (Franka's fingertip TCP), its z axis turned back to
# the hand so that a MuJoCo contact box under it (bottom face on the frame's origin) is the pad's contact face
frames:
  panda_pad: {parent: panda_hand, translation: [0.0, 0.0, 0.1034], rpy: [3.141592653589793, 0.0, 0.0]}
