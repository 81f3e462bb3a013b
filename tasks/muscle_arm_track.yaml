# Over-actuation (eqs. 19-22): the two joints of the muscle arm (robots/muscle_arm.yaml) track a joint
# trajectory with six muscles, M qdd + C + G = D f. The QP's decision is the muscle forces, 0 <= f <= f_max,
# under the metric N = I on them (eq. 22's), so every muscle pulls; eq. (22) itself (solver: oracle) asks
# antagonists to push. Measured figures: see examples/muscles.py and the README section "Contact and muscles".
robot: muscle_arm
metric: I
solver: daqp
cascade: gauss
rate: 1000
tone: 5.0
joint_space: {type: gravity_compensation, compensate: true}
stack:
  - - {name: joints, type: joint_trajectory, kp: 100, kd: 20,
       target: {type: sinusoid, center: rest, amplitude: [0.6, 0.8], frequency: 0.5, phase: [0.0, 1.0],
                fade_in: 1.0}}
simulation:
  plant: mujoco
