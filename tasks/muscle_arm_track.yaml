# Over-actuation (eqs. 19-22): the two joints of the muscle arm (robots/muscle_arm.yaml) track a joint
# trajectory with six muscles, M qdd + C + G = D f. The QP's decision is the muscle forces, 0 <= f <= f_max,
# under the metric N = I on them (eq. 22's), so every muscle pulls; eq. (22) itself (solver: oracle) asks
# antagonists to push. Measured (examples/muscles.py, MuJoCo, 6 s): joint RMS 0.63 mrad after the fade-in, every
# force in [0, f_max] on all ticks (0 .. 223 N); eq. (22) with tone 0 commands a push on every tick (down to
# -225 N), which the plant's muscles cannot make: joint RMS 0.50 rad.
robot: muscle_arm
metric: I
solver: daqp
cascade: gauss
rate: 1000
tone: 5.0
limits: {joints: true}      # torque: the muscles' 0 <= f <= f_max, always imposed
joint_space: {type: gravity_compensation, compensate: true}
stack:
  - - {name: joints, type: joint_trajectory, kp: 100, kd: 20,
       target: {type: sinusoid, center: rest, amplitude: [0.6, 0.8], frequency: 0.5, phase: [0.0, 1.0],
                fade_in: 1.0}}
simulation:
  plant: mujoco
