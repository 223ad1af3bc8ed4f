#!/usr/bin/env python3
"""Write ``stanford_arm.urdf`` and ``robot.yaml`` for the Stanford (Scheinman) arm from the tables below.

Every number of the model lives in this file, once, with its source; the URDF and ``robot.yaml`` next to
it are generated and must not be edited by hand. See ``README.md`` for the sources and the corrections.

    python generate_urdf.py            # (re)write stanford_arm.urdf and robot.yaml
    python generate_urdf.py --check    # exit 1 if the committed files differ from what would be written

Only numpy and the standard library are used.

Frame convention (standard Denavit-Hartenberg, Paul 1981):

* DH frame ``i`` (i = 0..6) is fixed in link ``i`` at its distal end; joint ``i`` moves along/about
  ``z_{i-1}``; ``T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.
* The URDF frame of link ``i`` ("L_i") is DH frame ``i-1`` carried along by joint ``i`` only:
  ``L_i = F_{i-1} Rz(q_i)`` (revolute) or ``L_i = F_{i-1} Tz(q_i)`` (prismatic). Its origin is on the
  joint axis and its z axis is the joint axis, as URDF requires. DH frame ``i`` is then the fixed
  transform ``F_i = L_i P_i`` with ``P_i = Tz(d_i) Tx(a_i) Rx(alpha_i)`` (revolute) or
  ``P_i = Rz(theta_i) Tx(a_i) Rx(alpha_i)`` (prismatic; Rz and Tz commute).
* Hence URDF joint ``i`` has origin ``P_{i-1}`` (``P_0`` = identity) and axis ``0 0 1``, and link
  ``i``'s ``<inertial>`` is the DH-frame-``i`` mass data moved by ``P_i``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
URDF_PATH = HERE / "stanford_arm.urdf"
YAML_PATH = HERE / "robot.yaml"

PI = math.pi
DEG = PI / 180.0
INCH = 0.0254  # m
CM = 0.01  # m

# ---------------------------------------------------------------------------------------------------
# Kinematics. Standard DH table of R. P. Paul, "Modelling, trajectory calculation and servoing of a
# computer controlled arm", Stanford AIM-177 (1972), Fig. 2.3, as transcribed in P. Corke's Robotics
# Toolbox (robotics-toolbox-matlab models/mdl_stanford.m, and the 2002 stanford.m / robot/stanford.py).
# robotics-toolbox-python models/DH/Stanford.py is not this table: it has d6 = 0 and a3 = 0.0203 (README).
# d1 = 0.412 m (shoulder height above the base plate) is Corke's value; AIM-177 itself was not available
# to check it (d1 only moves the arm up and down: no effect on the dynamics in a vertical gravity field).
# Columns: theta offset [rad], d [m], a [m], alpha [rad]. For the prismatic joint 3, d3 = q3 is the
# variable and theta3 = -pi/2 is fixed; for the revolute joints theta_i = q_i + offset (offsets are 0).
# ---------------------------------------------------------------------------------------------------
JOINT_TYPES = ("revolute", "revolute", "prismatic", "revolute", "revolute", "revolute")  # R R P R R R
DH = np.array(
    [
        # theta     d       a     alpha
        [0.0, 0.412, 0.0, -PI / 2],  # 1  waist, about the vertical base axis
        [0.0, 0.154, 0.0, +PI / 2],  # 2  shoulder; d2 = shoulder offset
        [-PI / 2, 0.0, 0.0, 0.0],  # 3  boom (prismatic): d3 = q3, theta3 fixed at -pi/2
        [0.0, 0.0, 0.0, -PI / 2],  # 4  wrist roll about the boom axis
        [0.0, 0.0, 0.0, +PI / 2],  # 5  wrist pitch
        [0.0, 0.263, 0.0, 0.0],  # 6  hand rotate; d6 = wrist centre to hand frame, mdl_stanford.m's value
    ]
)

# ---------------------------------------------------------------------------------------------------
# Dynamics. R. P. Paul, "Robot Manipulators: Mathematics, Programming, and Control", MIT Press 1981,
# Tables 6.4-6.6, as transcribed in Corke's toolbox (stanford.m 2002 / robot/stanford.py); armature
# ("Jm", reflected motor inertia, gear ratio 1) from the same file. All in DH link frame i.
# ---------------------------------------------------------------------------------------------------
MASS = np.array([9.29, 5.01, 4.25, 1.08, 0.63, 0.51])  # kg, Paul Table 6.4

# Centre of mass of link i in DH frame i, as printed in the transcription, and the unit it is in.
# Correction C1: the transcription mixes units. r2, r3, r5, r6 are in centimetres (read as metres they put
# the COM of link 2 1.05 m off a 0.15 m shoulder, of the boom 6.4 m behind the wrist, of the 0.63 kg wrist
# 0.57 m and of the 0.51 kg hand 1.55 m away); r1 and r4 are in metres (each about 0.11 m from the frame
# origin, which fits a 9.3 kg turret with its motor opposite the boom and a roll housing carrying the
# pitch motor behind the wrist; read as cm they would be ~1 mm).
COM_AS_PRINTED = np.array(
    [
        [0.0, 0.0175, -0.1105],
        [0.0, -1.054, 0.0],
        [0.0, 0.0, -6.447],
        [0.0, 0.092, -0.054],
        [0.0, 0.0, 0.566],
        [0.0, 0.0, 1.554],
    ]
)
COM_UNIT = np.array([1.0, CM, CM, 1.0, CM, CM])  # metres per printed unit
COM = COM_AS_PRINTED * COM_UNIT[:, None]  # m, DH frame i

# Principal moments of inertia about the centre of mass, along the axes of DH frame i (products of inertia
# are zero in the source). Paul Table 6.6 via Corke. They are about the COM, not the frame origin: with
# r4 = (0, 0.092, -0.054) m, link 4's Ixx about its frame origin would be at least m4 (ry^2 + rz^2) =
# 0.0123 kg m^2, more than the tabulated 0.002.
INERTIA_AS_PRINTED = np.array(
    [
        # Ixx     Iyy     Izz       kg m^2
        [0.276, 0.255, 0.071],
        [0.108, 0.018, 0.100],
        [2.51, 2.51, 0.006],  # implausibly large for a ~1 m, 4.25 kg boom; kept (see README, N1)
        [0.002, 0.001, 0.001],  # Ixx = Iyy + Izz exactly: degenerate (a body of zero thickness)
        [0.003, 0.003, 0.0004],
        [0.013, 0.013, 0.0003],
    ]
)
INERTIA = INERTIA_AS_PRINTED.copy()
# Correction C2: link 4's moments satisfy the triangle inequality only with equality (an infinitely thin
# plate). Ixx lowered from 0.002 to 0.0018 (still 0.002 to the source's precision): Iyy + Izz - Ixx =
# 2 m4 <x^2> then gives an rms thickness of 9.6 mm along x4, about a 33 mm thick housing.
INERTIA[3, 0] = 0.0018

# Reflected armature (motor rotor) inertia per joint, gear ratio 1 ("Jm" in Corke's model, from Paul).
# kg m^2 for the revolute joints, kg (reflected mass) for the prismatic joint 3.
ARMATURE = np.array([0.953, 2.193, 0.782, 0.106, 0.097, 0.020])
GEAR_RATIO = 1.0

# ---------------------------------------------------------------------------------------------------
# Limits. Sources and assumptions: README.md, "Limits".
# ---------------------------------------------------------------------------------------------------
# Position. Revolute: Dobrotin & Scheinman, "Design of a computer controlled manipulator for robot
# research", IJCAI 1973, as quoted in Corke's mdl_stanford.m (+/-170 deg, wrist pitch +/-90 deg).
# Prismatic: q3 is the distance from the shoulder (joint 2) axis to the wrist centre along the boom.
# Minimum 12 in (Corke, scaled from a photograph); stroke 75 cm ("#3- 75 cm. total linear motion",
# V. Scheinman, SPECIFICATIONS FOR THE STANFORD ARM, SAIL file SPECS.S[1,VDS], 1974). The resulting
# maximum reach sqrt(q3max^2 + d2^2) + d6 = 1.33 m agrees with the 52 in quoted from the IJCAI paper.
Q3_MIN = 12 * INCH
Q3_STROKE = 0.75
POSITION_LOWER = np.array([-170 * DEG, -170 * DEG, Q3_MIN, -170 * DEG, -90 * DEG, -170 * DEG])
POSITION_UPPER = np.array([170 * DEG, 170 * DEG, Q3_MIN + Q3_STROKE, 170 * DEG, 90 * DEG, 170 * DEG])

# Velocity: "MAX SPEED EACH JOINT, UNLOADED", SAIL SPECS.S[1,VDS] (1974): 3, 1.5 rad/s; 100 cm/s; 6, 6, 6
# rad/s. (Loaded with 2.2 kg against gravity: 2, 1 rad/s; 50 cm/s; 2, 2, 3 rad/s.)
VELOCITY = np.array([3.0, 1.5, 1.0, 6.0, 6.0, 6.0])  # rad/s (m/s for joint 3)

# Acceleration (assumed, no source found): each joint reaches its unloaded top speed in 0.5 s.
ACCELERATION_TIME = 0.5  # s
ACCELERATION = VELOCITY / ACCELERATION_TIME  # rad/s^2 (m/s^2)

# Jerk (assumed): full acceleration is reached in 50 ms (20/s x acceleration), the rule the pipeline's
# loader uses when a robot gives none; it keeps ramps slower than the arm's servo/structural response.
JERK_PER_S = 20.0
JERK = JERK_PER_S * ACCELERATION  # rad/s^3 (m/s^3)

# Effort (derived, no source found: the torque table of SPECS.S[1,VDS] was not retrievable). For each
# joint: 1.25 x max over the joint ranges of [M_ii(q) * ACCELERATION_i + |gravity_i(q)|] for this model
# with a 2.2 kg payload at the tool point (the spec's "loaded" case), rounded up to two significant digits.
# The maxima were 91.1, 141.2, 104.0, 12.8, 12.6, 0.244 (N m, N for joint 3); tests/test_stanford_arm_model.py
# checks that these efforts still cover the demand.
EFFORT_PAYLOAD_KG = 2.2
EFFORT_MARGIN = 1.25
# Joint 6 is the exception: its derived demand (0.244 N m) is only armature x acceleration, since the
# symmetric hand has no gravity torque about its axis; a motor that small would saturate under any
# feedback or an off-axis grasp. Assumed instead: the same wrist motor class as joints 4 and 5.
EFFORT = np.array([120.0, 180.0, 130.0, 16.0, 16.0, 16.0])  # N m (N for joint 3)

# ---------------------------------------------------------------------------------------------------
# Drives (robot.yaml ``drive:``, the realistic world). Everything at the joint (reflected through the gear).
# Sources and assumptions: README.md, "Drives". No published Stanford-arm figure exists for the gear ratios,
# the transmission stiffness or the friction; the PUMA 560 (a geared arm of the same inertia class: its
# reflected rotor inertias Jm G^2 = 0.78, 2.32, 0.58, 0.19, 0.17, 0.19 are close to Paul's Stanford values
# above) stands in where stated.
# ---------------------------------------------------------------------------------------------------
# Gear ratio, motor rad per joint rad: the PUMA 560's |G| (Corke & Armstrong-Helouvry 1994, as in Corke's
# Robotics Toolbox Puma560.py). Boom (joint 3), motor rad per metre: a PUMA-class rotor of 2.0e-4 kg m^2
# reflected to the boom's 0.782 kg needs G^2 = 0.782 / 2.0e-4, G = 62.5 rad/m (one motor turn per 0.10 m).
DRIVE_GEAR_RATIO = np.array([62.6111, 107.815, 62.5, 76.0364, 71.923, 76.686])
# Motor encoders: 1000 counts per motor revolution (a 250-line incremental encoder read in quadrature, the
# PUMA's class; assumed). Joint resolution 2 pi / (1000 G): 0.10, 0.058 mrad; 0.10 mm; 0.083, 0.087, 0.082 mrad.
# (The 1974 spec's 12-bit potentiometers, about 1.5 mrad, or its stated 1 mm repeatability with encoders,
# would put the tool point's quantisation above the assembly task's 0.5 mm insertion tolerance.)
DRIVE_ENCODER_COUNTS = np.array([1000.0] * 6)
# Stiffness (assumed, no published figure): the lowest locked-motor resonance sqrt(K / M_jj) / 2 pi over
# assembly_task (the part held where it is held, largest link-side M_jj: 5.65, 5.21 kg m^2; 7.136 kg;
# 0.1434, 0.1394, 0.00037 kg m^2) is about 19 and 20 Hz for joints 1-2, 15 Hz for the boom and 25 Hz for the
# wrist. (K was chosen for 10 Hz on joints 1-2 from a task analysis that mixed the sampled configurations
# across joints, 20.1 and 21.5 kg m^2; it is kept, the resonance stated as it is.) Joint 6's link (the hand
# about its own axis) is so light that 25 Hz needs only 9.3 N m/rad: the torque it transmits is its tiny
# inertia times the acceleration.
DRIVE_RESONANCE_HZ = np.array([19.0, 20.3, 15.0, 25.0, 25.0, 25.0])
DRIVE_STIFFNESS = np.array([8.0e4, 8.5e4, 6.3e4, 3.5e3, 3.4e3, 9.3])  # N m/rad (N/m for joint 3)
# Transmission damping (assumed): 5 % of critical on the locked-motor mode, D = 2 (0.05) sqrt(K M_jj,max),
# the light damping of a gear train with a compliant shaft.
DRIVE_DAMPING = np.array([127.0, 135.0, 67.0, 2.24, 2.18, 0.0059])  # N m s/rad (N s/m)
# Motor-side friction at the joint. Viscous: the PUMA 560's (Corke & Armstrong-Helouvry 1994, Corke's
# Puma560.py: B G^2). Coulomb: 5 % of the PUMA's (mean of Tc+ and |Tc-| times G: 26.0, 10.6, -, 1.07, 0.86,
# 0.56 N m), a calibration: at the PUMA's full level every controller stalls 3-7 mm from its targets (26 N m of
# waist friction against the default servo's 674 N m/rad is a 39 mrad dead band), far worse than the 1 mm
# repeatability the 1974 specification states for the arm with encoders; 5 % is the largest level, in steps of
# 5 %, at which the arm's own controller (the Stanford scheme) settles every move of assembly_task at speed 2
# within its 0.5-2 mm tolerance (at 10 % it misses the 0.5 mm transfer by 0.09 mm). The boom (a rack drive, no
# PUMA analogue) is assumed: 20 N s/m viscous, 1.5 N Coulomb (5 % of 30 N).
PUMA_COULOMB = np.array([26.0, 10.6, 30.0, 1.07, 0.86, 0.56])
COULOMB_FRACTION = 0.05
DRIVE_VISCOUS = np.array([5.80, 9.50, 20.0, 0.412, 0.427, 0.216])  # N m s/rad (N s/m)
DRIVE_COULOMB = np.round(COULOMB_FRACTION * PUMA_COULOMB, 6)  # N m (N)
# Current loop (assumed): the spec's linear current amplifiers, 1 kHz bandwidth.
DRIVE_CURRENT_LOOP_HZ = np.array([1000.0] * 6)

# Tool point: on the hand axis z6, TOOL_OFFSET beyond DH frame 6 (which d6 already puts at the hand),
# between the finger pads; past the hand's centre of mass (z6 = +15.5 mm). An assumption.
TOOL_OFFSET = 0.05  # m

# Home: boom vertical ("arm up", q2 = 0), boom at mid-stroke, wrist pitched 45 deg so that the wrist is
# away from its singularity (q5 = 0 aligns the roll and hand-rotate axes).
HOME_Q = np.array([0.0, 0.0, Q3_MIN + Q3_STROKE / 2, 0.0, PI / 4, 0.0])

GRAVITY = (0.0, 0.0, -9.81)  # m/s^2; joint 1's axis (base z) is vertical

# ---------------------------------------------------------------------------------------------------
# Geometry for drawing and collision: primitives only, in URDF link frames (L_i, see module docstring).
# Sizes are estimates (a 15 cm column, a 6.4 cm square boom as long as the 38 in rack, a compact wrist).
# Each entry: (name, shape, size, xyz, rpy); box size = (x, y, z), cylinder size = (radius, length) along z.
# ---------------------------------------------------------------------------------------------------
GEOMETRY = {
    # L_0 = base: z up, origin on the mounting plate under the waist axis.
    "base_link": [
        ("plate", "box", (0.22, 0.22, 0.025), (0.0, 0.0, 0.0125), (0.0, 0.0, 0.0)),
        ("column", "cylinder", (0.075, 0.30), (0.0, 0.0, 0.175), (0.0, 0.0, 0.0)),
    ],
    # L_1: z up (waist axis), origin at the base; the shoulder is at z = d1, offset along +y.
    "link1": [
        ("turret", "cylinder", (0.08, 0.15), (0.0, 0.0, 0.40), (0.0, 0.0, 0.0)),
        ("shoulder_motor", "box", (0.10, 0.12, 0.12), (0.0, -0.11, 0.40), (0.0, 0.0, 0.0)),
    ],
    # L_2: origin at the shoulder, z along the shoulder axis; the boom guide is at z = d2, boom along -y.
    "link2": [
        ("shoulder_hub", "cylinder", (0.06, 0.12), (0.0, 0.0, 0.06), (0.0, 0.0, 0.0)),
        ("boom_guide", "box", (0.12, 0.20, 0.12), (0.0, 0.0, 0.154), (0.0, 0.0, 0.0)),
    ],
    # L_3: origin at the wrist centre, z along the boom (shoulder -> wrist). The boom is 1.0 m long (the
    # 38 in rack): at full extension its tail is still in the 0.2 m shoulder guide, and at the home pose
    # (vertical, mid-stroke) it clears the base plate.
    "link3": [
        ("boom", "box", (0.064, 0.064, 0.94), (0.0, 0.0, -0.53), (0.0, 0.0, 0.0)),
        ("boom_end", "box", (0.08, 0.08, 0.05), (0.0, 0.0, -0.085), (0.0, 0.0, 0.0)),
    ],
    # L_4: origin at the wrist centre, z along the boom; the pitch axis is +y.
    "link4": [
        ("roll_ring", "cylinder", (0.045, 0.03), (0.0, 0.0, -0.045), (0.0, 0.0, 0.0)),
        ("yoke_left", "box", (0.05, 0.01, 0.06), (0.0, 0.045, -0.005), (0.0, 0.0, 0.0)),
        ("yoke_right", "box", (0.05, 0.01, 0.06), (0.0, -0.045, -0.005), (0.0, 0.0, 0.0)),
    ],
    # L_5: origin at the wrist centre, z along the pitch axis; the hand points along -y.
    "link5": [
        ("pitch_hub", "cylinder", (0.03, 0.08), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ("neck", "box", (0.04, 0.05, 0.04), (0.0, -0.055, 0.0), (0.0, 0.0, 0.0)),
    ],
    # L_6: origin at the wrist centre, z along the hand axis; DH frame 6 is at z = d6.
    "link6": [
        ("rotate", "cylinder", (0.03, 0.16), (0.0, 0.0, 0.16), (0.0, 0.0, 0.0)),
        ("palm", "box", (0.12, 0.05, 0.04), (0.0, 0.0, 0.26), (0.0, 0.0, 0.0)),
        ("finger_left", "box", (0.015, 0.04, 0.08), (0.045, 0.0, 0.32), (0.0, 0.0, 0.0)),
        ("finger_right", "box", (0.015, 0.04, 0.08), (-0.045, 0.0, 0.32), (0.0, 0.0, 0.0)),
    ],
}

LINK_NAMES = ("base_link", "link1", "link2", "link3", "link4", "link5", "link6")
JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 7))
TOOL_LINK = "tool"
COLORS = {
    "base_link": "0.25 0.25 0.28 1",
    "link1": "0.55 0.55 0.60 1",
    "link2": "0.70 0.45 0.20 1",
    "link3": "0.80 0.80 0.82 1",
    "link4": "0.70 0.45 0.20 1",
    "link5": "0.55 0.55 0.60 1",
    "link6": "0.20 0.20 0.22 1",
}


# ---------------------------------------------------------------------------------------------------
# Transforms
# ---------------------------------------------------------------------------------------------------
def rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, c, -s, 0.0], [0.0, s, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def trans(x: float, y: float, z: float) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = (x, y, z)
    return out


def post_joint_transform(i: int) -> np.ndarray:
    """P_i: the fixed transform from URDF link frame L_i to DH frame i (i = 1..6; index i-1 in DH)."""
    theta, d, a, alpha = DH[i - 1]
    if JOINT_TYPES[i - 1] == "prismatic":
        return rot_z(theta) @ trans(a, 0.0, 0.0) @ rot_x(alpha)
    return trans(0.0, 0.0, d) @ trans(a, 0.0, 0.0) @ rot_x(alpha)


def rpy_from_rotation(rotation: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    pitch = math.asin(max(-1.0, min(1.0, -rotation[2, 0])))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(rotation[2, 1], rotation[2, 2])
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-rotation[0, 1], rotation[1, 1])
    return roll, pitch, yaw


# ---------------------------------------------------------------------------------------------------
# URDF text
# ---------------------------------------------------------------------------------------------------
def fmt(value: float) -> str:
    """Shortest decimal of a float rounded to 15 significant digits (drops noise such as 0.39449999999999996)."""
    value = float(f"{float(value):.15g}")
    if abs(value) < 1e-15:
        value = 0.0
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def fmt3(values) -> str:
    return " ".join(fmt(v) for v in values)


def origin_xml(transform: np.ndarray) -> str:
    xyz = transform[:3, 3]
    rpy = rpy_from_rotation(transform[:3, :3])
    return f'<origin xyz="{fmt3(xyz)}" rpy="{fmt3(rpy)}"/>'


def geometry_xml(shape: str, size) -> str:
    if shape == "box":
        return f'<box size="{fmt3(size)}"/>'
    radius, length = size
    return f'<cylinder radius="{fmt(radius)}" length="{fmt(length)}"/>'


def link_xml(name: str, inertial: str | None) -> list[str]:
    lines = [f'  <link name="{name}">']
    if inertial:
        lines.append(inertial)
    for part, shape, size, xyz, rpy in GEOMETRY.get(name, []):
        origin = f'<origin xyz="{fmt3(xyz)}" rpy="{fmt3(rpy)}"/>'
        geometry = geometry_xml(shape, size)
        lines += [
            f'    <visual name="{name}_{part}">',
            f"      {origin}",
            f"      <geometry>{geometry}</geometry>",
            f'      <material name="{name}_color"><color rgba="{COLORS[name]}"/></material>',
            "    </visual>",
            f'    <collision name="{name}_{part}">',
            f"      {origin}",
            f"      <geometry>{geometry}</geometry>",
            "    </collision>",
        ]
    lines.append("  </link>")
    return lines


def inertial_xml(i: int) -> str:
    """Link i's mass data: given in DH frame i, placed in URDF frame L_i through P_i."""
    post = post_joint_transform(i)
    com_in_link = post[:3, :3] @ COM[i - 1] + post[:3, 3]
    frame = np.eye(4)
    frame[:3, :3] = post[:3, :3]  # inertia axes = DH frame i axes
    frame[:3, 3] = com_in_link
    ixx, iyy, izz = INERTIA[i - 1]
    return "\n".join(
        [
            "    <inertial>",
            f"      {origin_xml(frame)}",
            f'      <mass value="{fmt(MASS[i - 1])}"/>',
            f'      <inertia ixx="{fmt(ixx)}" ixy="0" ixz="0" iyy="{fmt(iyy)}" iyz="0" izz="{fmt(izz)}"/>',
            "    </inertial>",
        ]
    )


def joint_xml(i: int) -> list[str]:
    parent, child = LINK_NAMES[i - 1], LINK_NAMES[i]
    origin = np.eye(4) if i == 1 else post_joint_transform(i - 1)
    return [
        f'  <joint name="{JOINT_NAMES[i - 1]}" type="{JOINT_TYPES[i - 1]}">',
        f'    <parent link="{parent}"/>',
        f'    <child link="{child}"/>',
        f"    {origin_xml(origin)}",
        '    <axis xyz="0 0 1"/>',
        f'    <limit lower="{fmt(POSITION_LOWER[i - 1])}" upper="{fmt(POSITION_UPPER[i - 1])}"'
        f' effort="{fmt(EFFORT[i - 1])}" velocity="{fmt(VELOCITY[i - 1])}"/>',
        "  </joint>",
    ]


def transmission_xml(i: int) -> list[str]:
    joint = JOINT_NAMES[i - 1]
    return [
        f'  <transmission name="{joint}_transmission">',
        "    <type>transmission_interface/SimpleTransmission</type>",
        f'    <joint name="{joint}">',
        "      <hardwareInterface>EffortJointInterface</hardwareInterface>",
        "    </joint>",
        f'    <actuator name="{joint}_motor">',
        f'      <drake:rotor_inertia value="{fmt(ARMATURE[i - 1])}"/>',
        f'      <drake:gear_ratio value="{fmt(GEAR_RATIO)}"/>',
        "    </actuator>",
        "  </transmission>",
    ]


def render_urdf() -> str:
    tool = post_joint_transform(6) @ trans(0.0, 0.0, TOOL_OFFSET)
    lines = [
        '<?xml version="1.0"?>',
        "<!-- GENERATED by generate_urdf.py from its source tables; do not edit. See README.md. -->",
        "<!-- Stanford (Scheinman) arm, joints R R P R R R. Kinematics: Paul, Stanford AIM-177 (1972), standard DH;",
        "     dynamics: Paul, Robot Manipulators (MIT Press 1981), Tables 6.4-6.6, via Corke's Robotics Toolbox,",
        "     with the unit and inertia corrections listed in README.md. Link frame i sits on joint i's axis",
        "     (z = axis): DH frame i-1 moved by joint i; mass data are given in DH frame i. -->",
        '<robot name="stanford_arm" xmlns:drake="http://drake.mit.edu">',
        '  <link name="world"/>',
        '  <joint name="world_joint" type="fixed">',
        '    <parent link="world"/>',
        '    <child link="base_link"/>',
        '    <origin xyz="0 0 0" rpy="0 0 0"/>',
        "  </joint>",
    ]
    lines += link_xml("base_link", None)
    for i in range(1, 7):
        lines += joint_xml(i)
        lines += link_xml(LINK_NAMES[i], inertial_xml(i))
    lines += [
        f'  <joint name="{TOOL_LINK}_joint" type="fixed">',
        '    <parent link="link6"/>',
        f'    <child link="{TOOL_LINK}"/>',
        f"    {origin_xml(tool)}",
        "  </joint>",
        f'  <link name="{TOOL_LINK}"/>',
    ]
    for i in range(1, 7):
        lines += transmission_xml(i)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------------
# robot.yaml text
# ---------------------------------------------------------------------------------------------------
def render_robot_yaml() -> str:
    def floats(values) -> str:
        return "[" + ", ".join(repr(float(v)) for v in values) + "]"

    return (
        "\n".join(
            [
                "# GENERATED by generate_urdf.py from its source tables; do not edit. Sources: README.md.",
                "# Stanford (Scheinman) arm, R R P R R R. Kinematics Paul AIM-177 (1972); dynamics Paul 1981 via Corke's",
                "# Robotics Toolbox, corrected (README.md, Corrections); limits from Scheinman's 1974 SAIL spec and the",
                "# IJCAI 1973 paper where found, otherwise stated assumptions.",
                "name: stanford_arm",
                "title: Stanford (Scheinman) arm",
                "model: stanford_arm.urdf",
                'source: "Paul, Stanford AIM-177 (1972) DH; Paul, Robot Manipulators (MIT Press 1981) Tables 6.4-6.6 '
                'via Corke RTB mdl_stanford, corrected; limits Scheinman SAIL SPECS.S (1974) + stated assumptions"',
                f"tool_frame: {TOOL_LINK}",
                f"gravity_mps2: {floats(GRAVITY)}",
                f"# Assumed: each joint reaches its unloaded top speed (SAIL spec) in {ACCELERATION_TIME:g} s.",
                "# rad/s^2 (m/s^2 for joint3), joint order.",
                f"acceleration_limits: {floats(ACCELERATION)}",
                f"# Assumed: full acceleration reached in 50 ms ({JERK_PER_S:g}/s x acceleration). rad/s^3 (m/s^3 for joint3).",
                f"jerk_limits: {floats(JERK)}",
                "# Reflected rotor inertia (Paul's Jm, gear ratio 1), kg m^2 (kg for joint3); equals the URDF's",
                "# drake:rotor_inertia * drake:gear_ratio^2.",
                f"armature: {floats(ARMATURE * GEAR_RATIO**2)}",
                "# Boom vertical (arm up), boom at mid-stroke, wrist pitched 45 deg (off its singularity).",
                f"home_q: {floats(HOME_Q)}",
                "# Drives, per joint at the joint (N m, N m/rad, ...; N, N/m for joint3); sources: README.md, Drives.",
                "drive:",
                f"  motor_inertia: {floats(ARMATURE * GEAR_RATIO**2)}",
                f"  stiffness: {floats(DRIVE_STIFFNESS)}",
                f"  damping: {floats(DRIVE_DAMPING)}",
                f"  viscous_friction: {floats(DRIVE_VISCOUS)}",
                f"  coulomb_friction: {floats(DRIVE_COULOMB)}",
                f"  gear_ratio: {floats(DRIVE_GEAR_RATIO)}",
                f"  encoder_counts_per_rev: {floats(DRIVE_ENCODER_COUNTS)}",
                f"  current_loop_bandwidth_hz: {floats(DRIVE_CURRENT_LOOP_HZ)}",
            ]
        )
        + "\n"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare with the committed files")
    args = parser.parse_args(argv)
    outputs = {URDF_PATH: render_urdf(), YAML_PATH: render_robot_yaml()}
    if args.check:
        stale = [p.name for p, text in outputs.items() if not p.is_file() or p.read_text() != text]
        for name in stale:
            print(f"{name} differs from what generate_urdf.py writes; run it to regenerate", file=sys.stderr)
        return 1 if stale else 0
    for path, text in outputs.items():
        path.write_text(text)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
