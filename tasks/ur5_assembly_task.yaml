# Peg-in-hole pick and place for the UR5 (the modern comparison arm): the same cycle as assembly_task.yaml,
# laid out inside the UR5's reach (0.85 m) in front of its base. Positions in metres in the world (base at
# the origin), orientations roll-pitch-yaw in degrees: rpy_deg [180, 0, -90] is the home pose's tool
# orientation, tool0's z axis pointing straight down.
# A gross move that ends where a fine move starts settles to that fine move's tolerance, so the fine move
# (the insert above all) begins within its own clearance. The fine moves are speed-limited as a cobot cell
# runs them (contact and insertion at 20 mm/s at speed factor 1): fine motions take about 60 % of the cycle,
# gross motions about 25 %.
title: Peg-in-hole pick and place (UR5)
robot: ur5
tool:
  frame: tool0
  # Tool point: the fingertip centre of a parallel gripper, 0.15 m out along the flange axis.
  p_FT: [0.0, 0.0, 0.15]
part:
  # Steel peg, diameter 30 mm, length 120 mm (7850 kg/m^3): m = 0.666 kg; Ixx = Iyy = m (3 r^2 + L^2) / 12,
  # Izz = m r^2 / 2 about its centre of mass, z along the peg axis (the tool axis when grasped).
  name: peg
  mass_kg: 0.666
  inertia_kgm2: [8.37e-4, 8.37e-4, 7.49e-5, 0.0, 0.0, 0.0]
  # Grasped 20 mm below its top: the centre of mass is 40 mm further along the tool axis.
  p_TP: [0.0, 0.0, 0.04]
limits:
  effort_fraction: 0.8
start: home
steps:
  - {type: move, kind: gross, name: to pre-grasp, tolerance_mm: 1.0,
     target: {p_WT: [0.45, 0.25, 0.17], rpy_deg: [180, 0, -90]}}
  # Guarded approach: down to just above the peg at 100 mm/s, then onto it at 20 mm/s (contact speed).
  - {type: move, kind: fine, name: approach, tolerance_mm: 1.0, speed_limit_mm_s: 100,
     target: {p_WT: [0.45, 0.25, 0.125], rpy_deg: [180, 0, -90]}}
  - {type: move, kind: fine, name: touch, tolerance_mm: 0.5, speed_limit_mm_s: 20,
     target: {p_WT: [0.45, 0.25, 0.11], rpy_deg: [180, 0, -90]}}
  - {type: grasp, name: close gripper}
  - {type: dwell, name: gripper settles, duration_s: 0.3}
  - {type: move, kind: fine, name: lift, tolerance_mm: 1.0, speed_limit_mm_s: 120,
     target: {p_WT: [0.45, 0.25, 0.17], rpy_deg: [180, 0, -90]}}
  - {type: move, kind: gross, name: transfer, tolerance_mm: 0.5,
     via: [{p_WT: [0.5, 0.0, 0.3], rpy_deg: [180, 0, -90]}],
     target: {p_WT: [0.4, -0.3, 0.17], rpy_deg: [180, 0, -90]}}
  # Alignment: down to the hole's chamfer at 80 mm/s, then the insertion proper at 20 mm/s (20 mm deep).
  - {type: move, kind: fine, name: align, tolerance_mm: 0.5, speed_limit_mm_s: 80,
     target: {p_WT: [0.4, -0.3, 0.145], rpy_deg: [180, 0, -90]}}
  - {type: move, kind: fine, name: insert, tolerance_mm: 0.5, speed_limit_mm_s: 20,
     target: {p_WT: [0.4, -0.3, 0.125], rpy_deg: [180, 0, -90]}}
  - {type: release, name: open gripper}
  - {type: dwell, name: gripper opens, duration_s: 0.3}
  - {type: move, kind: fine, name: retract, tolerance_mm: 1.0, speed_limit_mm_s: 120,
     target: {p_WT: [0.4, -0.3, 0.17], rpy_deg: [180, 0, -90]}}
  - {type: move, kind: gross, name: home, tolerance_mm: 2.0, target: home}
