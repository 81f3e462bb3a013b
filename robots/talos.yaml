# Talos humanoid (example-robot-data talos_reduced) on a free-flyer base, rest posture half-sitting.
name: talos
description: Talos humanoid, floating base, 32 actuated joints
urdf: talos_data/robots/talos_reduced.urdf
srdf: talos_data/srdf/talos.srdf
reference: half_sitting
base: floating
end_effector: gripper_left_base_link
