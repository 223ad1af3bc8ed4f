# assembly_task as it stood before its fine moves were speed-limited: the ideal-world regression's cycle
# (test_world.py, data/ideal_world_assembly_speed2.json) runs it.
# Peg-in-hole pick and place for the Stanford arm, the kind of assembly cycle the CSM is meant to speed up:
# home -> gross to pre-grasp -> fine straight-line approach -> grasp -> fine lift -> gross transfer through
# a via point -> fine straight-line insert (0.5 mm) -> release -> fine retract -> gross home.
#
# World frame = the arm's base frame (joint1 vertical through the origin, shoulder 0.412 m up). Positions in
# metres, orientations roll-pitch-yaw in degrees; rpy_deg [180, 0, 180] points the tool axis straight down.
# With the tool vertical the wrist centre is 0.263 m above the tool point, and the wrist pitch (joint5,
# +-90 deg) can only point the tool down while the wrist centre is below the shoulder: the work surface is
# at z = 0 (the fixtures sit low beside the base), where joint5 stays between 83 and 88 deg (88 at the via
# point). Pick and place are 0.65 m and 0.63 m out (boom 0.60-0.64 m, inside its 0.30-1.05 m stroke),
# 51 deg apart in azimuth; gross moves span 0.5-1.4 m, fine moves 35-40 mm along world z.
# A gross move that ends where a fine move starts settles to that fine move's tolerance, so the fine move
# (the insert above all) begins within its own clearance.
title: Peg-in-hole pick and place (Stanford arm)
robot: stanford_arm
tool:
  frame: tool
  # Tool point: the fingertip centre, at the tool frame's origin.
  p_FT: [0.0, 0.0, 0.0]
part:
  # Steel peg, diameter 30 mm, length 120 mm (7850 kg/m^3): m = 0.666 kg; Ixx = Iyy = m (3 r^2 + L^2) / 12,
  # Izz = m r^2 / 2 about its centre of mass, z along the peg axis (the tool axis when grasped).
  name: peg
  mass_kg: 0.666
  inertia_kgm2: [8.37e-4, 8.37e-4, 7.49e-5, 0.0, 0.0, 0.0]
  # Grasped 20 mm below its top: the centre of mass is 40 mm further along the tool axis.
  p_TP: [0.0, 0.0, 0.04]
limits:
  # Plan with 80 % of each actuator's effort limit; the rest is headroom for the feedback servo.
  effort_fraction: 0.8
start: home
steps:
  - {type: move, kind: gross, name: to pre-grasp, tolerance_mm: 1.0,
     target: {p_WT: [0.6, 0.25, 0.06], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: fine, name: approach, tolerance_mm: 1.0,
     target: {p_WT: [0.6, 0.25, 0.02], rpy_deg: [180, 0, 180]}}
  - {type: grasp, name: close gripper}
  - {type: dwell, name: gripper settles, duration_s: 0.2}
  - {type: move, kind: fine, name: lift, tolerance_mm: 1.0,
     target: {p_WT: [0.6, 0.25, 0.06], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: gross, name: transfer, tolerance_mm: 0.5,
     via: [{p_WT: [0.62, -0.02, 0.08], rpy_deg: [180, 0, 180]}],
     target: {p_WT: [0.55, -0.3, 0.06], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: fine, name: insert, tolerance_mm: 0.5,
     target: {p_WT: [0.55, -0.3, 0.025], rpy_deg: [180, 0, 180]}}
  - {type: release, name: open gripper}
  - {type: dwell, name: gripper opens, duration_s: 0.2}
  - {type: move, kind: fine, name: retract, tolerance_mm: 1.0,
     target: {p_WT: [0.55, -0.3, 0.06], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: gross, name: home, tolerance_mm: 2.0, target: home}
