# Peg-in-hole pick and place for the Stanford arm, an assembly cycle of the kind the CSM is meant to speed up:
# home -> gross to pre-grasp -> guarded fine approach and touch -> grasp -> fine lift -> gross transfer through
# a via point -> fine alignment and insertion (0.5 mm) -> release -> fine retract -> gross home. The fine moves
# are speed-limited as a cell runs them (contact and insertion at 10 mm/s at speed factor 1), so that, as in
# the Draper Laboratory study Raibert & Horn cite, fine motions take about 60 % of the cycle and gross motions
# about 25 % (report.md gives the composition per controller).
#
# World frame = the arm's base frame (joint1 vertical through the origin, shoulder 0.412 m up). Positions in
# metres, orientations roll-pitch-yaw in degrees; rpy_deg [180, 0, 180] points the tool axis straight down.
# With the tool vertical the wrist centre is 0.263 m above the tool point, and the wrist pitch (joint5,
# +-90 deg) can only point the tool down while the wrist centre is below the shoulder: the work surface is
# at z = 0 (the fixtures sit low beside the base), where joint5 stays between 83 and 88 deg (88 at the via
# point). Pick and place are 0.65 m and 0.63 m out (boom 0.60-0.64 m, inside its 0.30-1.05 m stroke),
# 51 deg apart in azimuth; gross moves span 0.5-1.4 m, fine moves 15-65 mm along world z.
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
     target: {p_WT: [0.6, 0.25, 0.08], rpy_deg: [180, 0, 180]}}
  # Guarded approach: down to just above the peg at 50 mm/s, then onto it at 10 mm/s (contact speed).
  - {type: move, kind: fine, name: approach, tolerance_mm: 1.0, speed_limit_mm_s: 50,
     target: {p_WT: [0.6, 0.25, 0.035], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: fine, name: touch, tolerance_mm: 0.5, speed_limit_mm_s: 10,
     target: {p_WT: [0.6, 0.25, 0.02], rpy_deg: [180, 0, 180]}}
  - {type: grasp, name: close gripper}
  - {type: dwell, name: gripper settles, duration_s: 0.3}
  - {type: move, kind: fine, name: lift, tolerance_mm: 1.0, speed_limit_mm_s: 60,
     target: {p_WT: [0.6, 0.25, 0.08], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: gross, name: transfer, tolerance_mm: 0.5,
     via: [{p_WT: [0.62, -0.02, 0.08], rpy_deg: [180, 0, 180]}],
     target: {p_WT: [0.55, -0.3, 0.08], rpy_deg: [180, 0, 180]}}
  # Alignment: down to the hole's chamfer at 40 mm/s, then the insertion proper at 10 mm/s (40 mm deep).
  - {type: move, kind: fine, name: align, tolerance_mm: 0.5, speed_limit_mm_s: 40,
     target: {p_WT: [0.55, -0.3, 0.055], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: fine, name: insert, tolerance_mm: 0.5, speed_limit_mm_s: 10,
     target: {p_WT: [0.55, -0.3, 0.015], rpy_deg: [180, 0, 180]}}
  - {type: release, name: open gripper}
  - {type: dwell, name: gripper opens, duration_s: 0.3}
  - {type: move, kind: fine, name: retract, tolerance_mm: 1.0, speed_limit_mm_s: 60,
     target: {p_WT: [0.55, -0.3, 0.08], rpy_deg: [180, 0, 180]}}
  - {type: move, kind: gross, name: home, tolerance_mm: 2.0, target: home}
