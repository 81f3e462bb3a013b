# Talos humanoid (example-robot-data talos_reduced) on a free-flyer base, rest posture half-sitting.
name: talos
description: Talos humanoid, floating base, 32 actuated joints
urdf: talos_data/robots/talos_reduced.urdf
srdf: talos_data/srdf/talos.srdf
reference: half_sitting
base: floating
# half-sitting rolls the soles by 1.7 mrad; flat soles stand on a flat floor
q_rest: {leg_left_6_joint: 0.0, leg_right_6_joint: 0.0}
end_effector: gripper_left_base_link
# the sole frames it stands on (MuJoCo puts a 0.2 x 0.1 m box under each: none is declared here)
feet: [left_sole_link, right_sole_link]
