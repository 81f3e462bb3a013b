# Wiping (hybrid position/force, eqs. 39-42): the panda's pad (a 1 cm sphere at the fingertips) draws a
# circle of 10 cm diameter (4 s a turn, faded in over 2 s) on a table while pressing 10 N into it; N = M^-1.
# Level 0: the pad moves along the table plane and presses (hybrid_force), and stays upright.
# Measured (examples/wiping.py, MuJoCo, 10 s, t >= 3 s): along the table RMS 0.040 mm; normal force mean 9.995 N,
# but per tick 0 .. 36 N (RMS error 11.3 N: MuJoCo's sliding soft contact hops; 50 ms means within 4.1 N). On a
# frictionless table: 0.006 mm RMS, 10.000 N on every tick.
robot: panda
metric: M^-1
solver: daqp
cascade: gauss
rate: 1000
joint_space: {type: rest_posture, kp: 10, kd: 6, compensate: true}
limits: {torque: true, joints: true}
stack:
  - - {name: wipe, type: hybrid_force, frame: panda_pad, force: 10.0, kp: 400, kd: 40, kd_normal: 10,
       surface: {type: plane, normal: [0, 0, 1], point: initial},
       target: {type: sinusoid, center: initial, amplitude: [0.05, 0.05, 0.0], frequency: 0.25,
                phase: [1.5707963267948966, 0.0, 0.0], fade_in: 2.0}}
    - {name: upright, type: frame_orientation, frame: panda_pad, kp: 400, kd: 40, target: initial}
# the table: MuJoCo's floor raised to the pad at q_rest (z = 0.48687 m), a felt-like contact (20 ms), mu = 0.5
simulation:
  plant: mujoco
  options: {contact_spheres: {panda_pad: 0.01}, floor_height: 0.486869558, floor_friction: 0.5,
            contact_solref: [0.02, 1.0]}
