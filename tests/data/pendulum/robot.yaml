# A geared pendulum with motor-side viscous and Coulomb friction (the identification tests' friction case).
name: pendulum
title: Geared pendulum
model: pendulum.urdf
source: "test model"
tool_frame: arm
acceleration_limits: [8.0]
home_q: [0.0]
drive:
  motor_inertia: [0.05]
  stiffness: [20000.0]
  damping: [20.0]
  viscous_friction: [2.0]
  coulomb_friction: [0.8]
  gear_ratio: [100.0]
  encoder_counts_per_rev: [4096.0]
  current_loop_bandwidth_hz: [1000.0]
