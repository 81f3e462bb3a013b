base: {stack: talos_stand}
axes:
  plant: [mujoco, pinocchio]
