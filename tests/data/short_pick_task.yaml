# A short pick for the Stanford arm, for tests that run many jobs (sweeps on a cluster, Monte Carlo): gross to
# above the peg, a guarded fine approach, grasp, a fine lift with the part, gross home. Gross and fine moves, a
# part whose weight the model error changes: the shape of assembly_task at a fraction of its cycle.
title: Short pick (Stanford arm), for tests
robot: stanford_arm
tool:
  frame: tool
  p_FT: [0.0, 0.0, 0.0]
part:
  name: peg
  mass_kg: 0.666
  inertia_kgm2: [8.37e-4, 8.37e-4, 7.49e-5, 0.0, 0.0, 0.0]
  p_TP: [0.0, 0.0, 0.04]
limits:
  effort_fraction: 0.8
start: home
steps:
  - {type: move, kind: gross, name: to pre-grasp, tolerance_mm: 1.0,
     target: {p_WT: [0.6, 0.25, 0.05], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: fine, name: approach, tolerance_mm: 1.0, speed_limit_mm_s: 50,
     target: {p_WT: [0.6, 0.25, 0.02], rpy_deg: [180, 0, 180]}}
  - {type: grasp, name: close gripper}
  - {type: dwell, name: gripper settles, duration_s: 0.1}
  - {type: move, kind: fine, name: lift, tolerance_mm: 1.0, speed_limit_mm_s: 60,
     target: {p_WT: [0.6, 0.25, 0.05], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: gross, name: home, tolerance_mm: 2.0, target: home}
