#!/usr/bin/env python3
"""Generate robots/hrp2/hrp2.urdf from the figures in shared/reference/hrp2.md.

The URDF is the artefact the project uses; this script only makes it reproducible
(masses, geometry and limits live in one place below, and each link's inertia is
computed from the solids that form its visual/collision geometry).

    python3 tools/gen_hrp2.py            # writes robots/hrp2/hrp2.urdf
    python3 tools/check_hrp2.py          # checks it (needs `pip install pin numpy`)

Conventions: link frames are all parallel to the waist frame at the zero posture
(x forward, y left, z up); every joint axis is +x, +y or +z of its frame.
"""

from __future__ import annotations

import math
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "robots" / "hrp2" / "hrp2.urdf"

DEG = math.pi / 180.0

# --------------------------------------------------------------------------------------
# Solids. Each link is a list of (kind, dims, centre, mass) with axis-aligned solids:
#   ("box", (sx, sy, sz), (x, y, z), m)   ("cyl", (radius, length), (x, y, z), m), axis z
# The link's inertial is the composite of its solids (uniform solids, parallel axis).
# --------------------------------------------------------------------------------------


def solid_inertia(kind, dims, m):
    if kind == "box":
        sx, sy, sz = dims
        return np.diag([m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12])
    if kind == "cyl":
        r, h = dims
        ixx = m * (3 * r**2 + h**2) / 12
        return np.diag([ixx, ixx, m * r**2 / 2])
    raise ValueError(kind)


def composite(solids):
    mass = sum(s[3] for s in solids)
    if mass == 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    com = sum(s[3] * np.array(s[2], float) for s in solids) / mass
    inertia = np.zeros((3, 3))
    for kind, dims, c, m in solids:
        d = np.array(c, float) - com
        inertia += solid_inertia(kind, dims, m) + m * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def mirror(solids):
    """Mirror a right-side solid list to the left side (y -> -y)."""
    return [(k, d, (c[0], -c[1], c[2]), m) for k, d, c, m in solids]


# --------------------------------------------------------------------------------------
# Figures from hrp2.md (verified) and the project's choices (marked CHOSEN).
# --------------------------------------------------------------------------------------
HIP_YAW_Y = 0.06  # waist origin -> hip-yaw axis, lateral (verified)
HIP_RP_Y = 0.035  # hip-yaw axis -> hip roll/pitch axes, lateral (verified)
THIGH = 0.30  # verified
SHANK = 0.30  # verified
ANKLE_H = 0.105  # ankle axis -> sole (verified)
SOLE_X, SOLE_Y = 0.2172, 0.138  # verified
ANKLE_FROM_HEEL = 0.0933  # interpretation of "0.059 m / 0.0933 m from the sole's sides"
ANKLE_FROM_INNER = 0.059
SOLE_DX = SOLE_X / 2 - ANKLE_FROM_HEEL  # sole centre ahead of the ankle: 0.0153
SOLE_DY = SOLE_Y / 2 - ANKLE_FROM_INNER  # sole centre outboard of the ankle: 0.010
UPPER_ARM = 0.25  # verified
FOREARM = 0.25  # verified
CHEST_POS = (0.032, 0.0, 0.35)  # CHOSEN: waist -> chest yaw/pitch axes
HEAD_POS = (0.0, 0.0, 0.30)  # CHOSEN: chest -> head yaw/pitch axes
SHOULDER_POS = (0.008, -0.25, 0.18)  # CHOSEN: chest -> right shoulder axes
WRIST_FT_Z = -0.045  # CHOSEN: wrist axes -> wrist F/T sensor
GRIPPER_POS = (0.03, 0.0, -0.12)  # CHOSEN: wrist axes -> gripper (finger) axis
GRIPPER_TCP = (0.0, 0.0, -0.18)  # CHOSEN: wrist axes -> grasp point between the fingers
IMU_POS = (-0.13, 0.0, 0.118)  # verified, chest frame
CAM_POS = (0.035, 0.072, 0.045)  # verified, head frame (+y = left camera)
CAM_PITCH = 10 * DEG  # verified, pitched down
CAM_WIDE_POS = (0.07, 0.0, 0.09)  # CHOSEN: SLAM wide-angle camera, head frame

# Actuation (verified): gear ratio N and rotor inertia, joint order of one side.
LEG_N = [384.0, 240.0, 180.0, 200.0, 180.0, 100.0]
ARM_N = [219.23, 231.25, 266.67, 250.0, 145.45, 350.0, 200.0]
CHEST_N = [207.69, 381.54]
HEAD_N = [100.0, 100.0]

# Effort: eta * N * tau_motor_peak (CHOSEN motor classes, eta = 0.8).
ETA = 0.8
LEG_TAU_M = [0.40, 3.75, 3.75, 3.75, 3.75, 3.75]  # see the effort note in the header
CHEST_TAU_M = [0.6, 0.6]
HEAD_TAU_M = [0.15, 0.15]
ARM_TAU_M = [0.35, 0.35, 0.20, 0.35, 0.15, 0.15, 0.10]
# Velocity: motor no-load speed (CHOSEN 1000 rad/s, ~9500 rpm) / N.
MOTOR_SPEED = 1000.0

# Limits in degrees, right side (verified hip yaw, the rest unverified defaults).
LEG_LIM_R = [(-45, 30), (-35, 28), (-125, 42), (-3, 150), (-75, 42), (-20, 35)]
ARM_LIM_R = [(-180, 60), (-95, 10), (-90, 90), (-135, 0), (-90, 90), (-90, 90), (-16, 60)]
CHEST_LIM = [(-45, 45), (-5, 60)]
HEAD_LIM = [(-45, 45), (-30, 45)]
LEG_AXES = ["z", "x", "y", "y", "y", "x"]
ARM_AXES = ["y", "x", "z", "y", "z", "y", "y"]
# Joints whose limits mirror on the left side (roll about x and yaw about z).
LEG_MIRROR = [True, True, False, False, False, True]
ARM_MIRROR = [False, True, True, False, True, False, False]

# Masses (CHOSEN, 58.0 kg in total) and solids, right side.
WAIST = [
    ("box", (0.22, 0.26, 0.14), (-0.01, 0.0, 0.09), 8.5),  # pelvis frame, hip motors
    ("box", (0.12, 0.16, 0.06), (-0.02, 0.0, 0.19), 1.5),  # waist top, chest-yaw drive
]
LEG_R = [
    [("box", (0.10, 0.07, 0.08), (0.0, -0.0175, 0.0), 1.2)],  # LINK0: hip-yaw housing
    [("box", (0.08, 0.07, 0.08), (0.0, 0.0, 0.0), 0.8)],  # LINK1: hip roll/pitch cross
    [("box", (0.12, 0.11, 0.24), (0.0, 0.0, -0.13), 3.8)],  # LINK2: thigh
    [("cyl", (0.05, 0.24), (0.0, 0.0, -0.15), 2.2)],  # LINK3: shank
    [("box", (0.06, 0.06, 0.06), (0.0, 0.0, 0.0), 0.3)],  # LINK4: ankle cross
    [  # LINK5: foot, sole plate (bottom face on the sole plane) + ankle housing
        ("box", (SOLE_X, SOLE_Y, 0.03), (SOLE_DX, -SOLE_DY, -ANKLE_H + 0.015), 0.8),
        ("box", (0.08, 0.08, 0.05), (0.0, 0.0, -0.05), 0.4),
    ],
]
CHEST = [
    [("box", (0.08, 0.08, 0.04), (0.0, 0.0, 0.0), 0.8)],  # CHEST_LINK0: yaw/pitch cross
    [  # CHEST_LINK1: torso shell + computers, battery back-pack
        ("box", (0.22, 0.30, 0.30), (-0.035, 0.0, 0.16), 10.7),
        ("box", (0.12, 0.24, 0.24), (-0.16, 0.0, 0.13), 4.0),
    ],
]
HEAD = [
    [("box", (0.06, 0.06, 0.06), (0.0, 0.0, 0.0), 0.4)],  # HEAD_LINK0: neck
    [("box", (0.17, 0.20, 0.223), (0.0, 0.0, 0.0715), 2.1)],  # HEAD_LINK1: head
]
ARM_R = [
    [("box", (0.09, 0.09, 0.10), (0.0, 0.0, 0.0), 0.9)],  # LINK0: shoulder-pitch housing
    [("box", (0.06, 0.06, 0.06), (0.0, 0.0, 0.0), 0.5)],  # LINK1: shoulder roll
    [("cyl", (0.045, 0.20), (0.0, 0.0, -0.125), 1.7)],  # LINK2: upper arm
    [("cyl", (0.04, 0.20), (0.0, 0.0, -0.12), 1.2)],  # LINK3: forearm
    [("box", (0.05, 0.05, 0.05), (0.0, 0.0, 0.0), 0.3)],  # LINK4: wrist yaw
    [("box", (0.05, 0.09, 0.12), (0.0, 0.0, -0.105), 0.7)],  # LINK5: wrist pitch, F/T, palm
    [("box", (0.02, 0.06, 0.08), (0.0, 0.0, -0.04), 0.2)],  # LINK6: gripper finger
]


def f(x):
    """Format a float compactly and exactly enough."""
    if abs(x) < 1e-15:
        return "0"
    return f"{x:.12g}"


def vec(v):
    return " ".join(f(x) for x in v)


class Writer:
    def __init__(self):
        self.lines: list[str] = []

    def __call__(self, s=""):
        self.lines.append(s)

    def link(self, name, solids, colour="grey"):
        w = self
        mass, com, inertia = composite(solids)
        if not solids:
            w(f'  <link name="{name}"/>')
            return
        w(f'  <link name="{name}">')
        w("    <inertial>")
        w(f'      <origin xyz="{vec(com)}" rpy="0 0 0"/>')
        w(f'      <mass value="{f(mass)}"/>')
        w(
            f'      <inertia ixx="{f(inertia[0,0])}" ixy="{f(inertia[0,1])}" ixz="{f(inertia[0,2])}"'
            f' iyy="{f(inertia[1,1])}" iyz="{f(inertia[1,2])}" izz="{f(inertia[2,2])}"/>'
        )
        w("    </inertial>")
        for tag in ("visual", "collision"):
            for kind, dims, c, _m in solids:
                w(f"    <{tag}>")
                w(f'      <origin xyz="{vec(c)}" rpy="0 0 0"/>')
                if kind == "box":
                    w(f'      <geometry><box size="{vec(dims)}"/></geometry>')
                else:
                    w(f'      <geometry><cylinder radius="{f(dims[0])}" length="{f(dims[1])}"/></geometry>')
                if tag == "visual":
                    w(f'      <material name="{colour}"/>')
                w(f"    </{tag}>")
        w("  </link>")

    def revolute(self, name, parent, child, xyz, axis, lim_deg, effort, velocity):
        a = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}[axis]
        lo, hi = lim_deg
        w = self
        w(f'  <joint name="{name}" type="revolute">')
        w(f'    <parent link="{parent}"/>')
        w(f'    <child link="{child}"/>')
        w(f'    <origin xyz="{vec(xyz)}" rpy="0 0 0"/>')
        w(f'    <axis xyz="{a}"/>')
        w(
            f'    <limit lower="{f(lo * DEG)}" upper="{f(hi * DEG)}" effort="{f(effort)}"'
            f' velocity="{f(velocity)}"/>'
        )
        w(f"  </joint>")

    def fixed(self, name, parent, xyz, rpy=(0, 0, 0), comment=None):
        w = self
        if comment:
            w(f"  <!-- {comment} -->")
        w(f'  <joint name="{name}_joint" type="fixed">')
        w(f'    <parent link="{parent}"/>')
        w(f'    <child link="{name}"/>')
        w(f'    <origin xyz="{vec(xyz)}" rpy="{vec(rpy)}"/>')
        w("  </joint>")
        w(f'  <link name="{name}"/>')


HEADER = """<?xml version="1.0"?>
<!--
  hrp2.urdf: an HRP-2-LIKE model for walkvision, built from published figures.
  It is NOT the manufacturer's (Kawada/AIST) model, which is not public.
  Generated by tools/gen_hrp2.py (edit the figures there, re-run, then run
  tools/check_hrp2.py); sources as collected in shared/reference/hrp2.md:

  * Kaneko et al., "Humanoid robot HRP-2", ICRA 2004: 30 actuated DOF, height 1.539 m,
    mass about 58 kg with batteries.
  * The robot's public software (its users' pattern generator and dynamics code):
    joint names and order, leg geometry (waist->hip-yaw (0,-/+0.06,0), hip-yaw->hip
    roll/pitch (0,-/+0.035,0), zero vertical offset, thigh 0.30, shank 0.30, ankle->sole
    0.105), sole 0.2172 x 0.138 with ankle at 0.059 / 0.0933 m from the sole's sides,
    upper arm and forearm 0.25, IMU in the chest frame (-0.13, 0, 0.118), F/T sensors at
    the ankles and wrists, stereo cameras in the head frame (0.035, -/+0.072, 0.045)
    pitched down 10 deg, half-sitting posture, hip-yaw limits (right [-45, 30] deg,
    left [-30, 45] deg), gear ratios and rotor inertias (see armature.toml).
  * Unverified commonly quoted defaults: all other joint limits (mirrored for the left
    side on roll and yaw joints).
  * CHOSEN by this project (not published): chest axes at (0.032, 0, 0.35) in the waist
    frame, head axes at (0, 0, 0.30) and shoulders at (0.008, -/+0.25, 0.18) in the chest
    frame, wrist F/T 0.045 m below the wrist axes, gripper and grasp-point placement,
    the wide-angle camera pose, every link's mass, CoM and inertia, effort and velocity
    limits, and all box/cylinder geometry.

  Frames and conventions
  * Root link BODY (the waist); the free-flyer to the world is implicit (no world link).
  * At the zero posture every link frame is parallel to the waist frame: x forward,
    y left, z up. Joint axes are +x (roll), +y (pitch), +z (yaw) of the joint frame.
    Positive pitch about +y turns a link's downward vector toward -x: hip pitch < 0
    swings the thigh forward, knee > 0 bends the knee forward (shank behind the thigh),
    ankle pitch < 0 brings the foot back level. At half-sitting (hip -0.453786,
    knee 0.872665, ankle -0.418879) the waist origin is 0.3 cos26 + 0.3 cos24 + 0.105 =
    0.6487019 m above the sole (0.64870180 m with the 6-digit radian angles of
    half_sitting.toml) and the ankle 0.3 (sin26 - sin24) = 0.0094904 m ahead of the hip.
  * Joint order = depth-first order of the tree with children taken in FILE order:
    RLEG_JOINT0..5, LLEG_JOINT0..5, CHEST_JOINT0..1, HEAD_JOINT0..1, RARM_JOINT0..6,
    LARM_JOINT0..6 (the robot's own order). Note: parsers built on urdfdom (ROS,
    Pinocchio) order sibling joints by NAME instead; look joints up by name there.
  * Sole interpretation: the sole is 0.2172 m long (x) and 0.138 m wide (y). "Ankle at
    0.059 m / 0.0933 m from the sole's sides" is read as: the ankle axis is 0.059 m from
    the INNER edge (0.079 m from the outer edge) and 0.0933 m from the HEEL (0.1239 m
    from the toe). So the sole centre is 0.0153 m ahead of and 0.010 m outboard of the
    ankle, 0.105 m below it: r_sole at (0.0153, -0.010, -0.105) and l_sole at
    (0.0153, +0.010, -0.105) in the ankle-roll link frame. The sole boxes are exactly
    0.2172 x 0.138 m with their bottom face on the sole plane.
  * Camera frames use the BODY convention: x along the optical axis (forward), y left,
    z up. A simulator converts to the optical convention (z forward, x right, y down).
    "Pitched down 10 deg" is rpy = (0, +10 deg, 0) in the head frame.
  * Fixed frames (fixed joint + massless link, named <frame>_joint / <frame>):
    r_sole, l_sole, r_ankle_ft, l_ankle_ft (at the ankle axes, 0.105 m above the sole),
    r_wrist_ft, l_wrist_ft, r_gripper, l_gripper (grasp point), imu (chest),
    camera_left, camera_right (stereo pair), camera_wide (SLAM camera, CHOSEN pose).

  Masses: 58.0 kg in total (waist 10, chest 15.5, head 2.5, each leg 9.5, each arm 5.5),
  each link's inertial being the composite of its uniform box/cylinder solids (the same
  solids as its visual and collision geometry), so every inertia is positive definite
  and satisfies the triangle inequality. Tuned so that at half-sitting the CoM is about
  0.807 m above the soles and above the ankle midpoint (run tools/check_hrp2.py).
  Collision geometry is meant for contact with the world (feet, hands); adjacent links'
  solids overlap at the joints.

  Limits
  * effort = 0.8 * N * tau_m (gear ratio N from armature.toml, 80 % drive efficiency,
    tau_m a short-time peak motor torque per motor class, CHOSEN): leg pitch/roll drives
    3.75 N m (hip roll 720, hip pitch 540, knee 600, ankle pitch 540, ankle roll 300 N m),
    hip yaw 0.40 N m (123 N m); chest 0.6 N m (100, 183 N m); head 0.15 N m (12 N m);
    shoulder pitch/roll and elbow 0.35 N m (61, 65, 70 N m), shoulder yaw 0.20 N m
    (43 N m), wrist 0.15 N m (17, 42 N m), gripper 0.10 N m (16 N m). The leg figure is
    set by the nominal walk (0.78 s single support): the verified reflected rotor inertia
    N^2 I_rotor (22.5 kg m^2 at the ankle pitch) alone needs about 500 N m at the swing
    ankle's 22 rad/s^2, and a first choice of 1.5 N m (216 N m) saturated the swing ankle
    and the robot fell, in walkvision's simulator and in MuJoCo with the limits enforced
    (tools/replay_mujoco.py with its effort-limits option). Static check: the whole 58 kg on one foot at
    half-sitting with the ZMP at a sole corner needs hip roll 45, hip pitch 76, knee 123,
    ankle pitch 71, ankle roll 45 N m (tools/check_hrp2.py).
  * velocity = 1000 rad/s (motor no-load speed, ~9500 rpm, CHOSEN) / N, e.g. knee 5 rad/s.
-->
"""


def build():
    w = Writer()
    w(HEADER.rstrip())
    w('<robot name="hrp2">')
    for name, rgba in [("grey", "0.6 0.6 0.65 1"), ("blue", "0.2 0.3 0.7 1"), ("dark", "0.2 0.2 0.2 1")]:
        w(f'  <material name="{name}"><color rgba="{rgba}"/></material>')
    w()
    w("  <!-- ============ waist (root link; free-flyer implicit) ============ -->")
    w.link("BODY", WAIST)

    for side, s in (("R", -1.0), ("L", 1.0)):
        prefix = f"{side}LEG"
        low = side.lower()
        solids = LEG_R if side == "R" else [mirror(x) for x in LEG_R]
        w()
        w(f"  <!-- ============ {'right' if side == 'R' else 'left'} leg ============ -->")
        origins = [
            (0.0, s * HIP_YAW_Y, 0.0),
            (0.0, s * HIP_RP_Y, 0.0),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, -THIGH),
            (0.0, 0.0, -SHANK),
            (0.0, 0.0, 0.0),
        ]
        parent = "BODY"
        for i in range(6):
            lo, hi = LEG_LIM_R[i]
            if side == "L" and LEG_MIRROR[i]:
                lo, hi = -hi, -lo
            child = f"{prefix}_LINK{i}"
            w.revolute(
                f"{prefix}_JOINT{i}",
                parent,
                child,
                origins[i],
                LEG_AXES[i],
                (lo, hi),
                round(ETA * LEG_N[i] * LEG_TAU_M[i]),
                round(MOTOR_SPEED / LEG_N[i], 1),
            )
            w.link(child, solids[i], "blue" if i in (2, 3) else "grey")
            parent = child
        w.fixed(f"{low}_ankle_ft", parent, (0, 0, 0), comment="6-axis F/T sensor at the ankle axes, 0.105 m above the sole")
        w.fixed(
            f"{low}_sole",
            parent,
            (SOLE_DX, s * SOLE_DY, -ANKLE_H),
            comment="sole centre on the sole plane (0.0153 m ahead, 0.010 m outboard of the ankle)",
        )

    w()
    w("  <!-- ============ chest ============ -->")
    w.revolute("CHEST_JOINT0", "BODY", "CHEST_LINK0", CHEST_POS, "z", CHEST_LIM[0],
               round(ETA * CHEST_N[0] * CHEST_TAU_M[0]), round(MOTOR_SPEED / CHEST_N[0], 1))
    w.link("CHEST_LINK0", CHEST[0])
    w.revolute("CHEST_JOINT1", "CHEST_LINK0", "CHEST_LINK1", (0, 0, 0), "y", CHEST_LIM[1],
               round(ETA * CHEST_N[1] * CHEST_TAU_M[1]), round(MOTOR_SPEED / CHEST_N[1], 1))
    w.link("CHEST_LINK1", CHEST[1])
    w.fixed("imu", "CHEST_LINK1", IMU_POS, comment="IMU (gyrometer + accelerometer) in the chest frame")

    w()
    w("  <!-- ============ head ============ -->")
    w.revolute("HEAD_JOINT0", "CHEST_LINK1", "HEAD_LINK0", HEAD_POS, "z", HEAD_LIM[0],
               round(ETA * HEAD_N[0] * HEAD_TAU_M[0]), round(MOTOR_SPEED / HEAD_N[0], 1))
    w.link("HEAD_LINK0", HEAD[0])
    w.revolute("HEAD_JOINT1", "HEAD_LINK0", "HEAD_LINK1", (0, 0, 0), "y", HEAD_LIM[1],
               round(ETA * HEAD_N[1] * HEAD_TAU_M[1]), round(MOTOR_SPEED / HEAD_N[1], 1))
    w.link("HEAD_LINK1", HEAD[1], "dark")
    w.fixed("camera_left", "HEAD_LINK1", CAM_POS, (0, CAM_PITCH, 0),
            comment="stereo pair (body convention: x forward), pitched down 10 deg, baseline 0.144 m")
    w.fixed("camera_right", "HEAD_LINK1", (CAM_POS[0], -CAM_POS[1], CAM_POS[2]), (0, CAM_PITCH, 0))
    w.fixed("camera_wide", "HEAD_LINK1", CAM_WIDE_POS, (0, CAM_PITCH, 0),
            comment="wide-angle SLAM camera (pose CHOSEN, not published)")

    for side, s in (("R", -1.0), ("L", 1.0)):
        prefix = f"{side}ARM"
        low = side.lower()
        solids = ARM_R if side == "R" else [mirror(x) for x in ARM_R]
        w()
        w(f"  <!-- ============ {'right' if side == 'R' else 'left'} arm ============ -->")
        origins = [
            (SHOULDER_POS[0], s * abs(SHOULDER_POS[1]), SHOULDER_POS[2]),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, -UPPER_ARM),
            (0.0, 0.0, -FOREARM),
            (0.0, 0.0, 0.0),
            GRIPPER_POS,
        ]
        parent = "CHEST_LINK1"
        for i in range(7):
            lo, hi = ARM_LIM_R[i]
            if side == "L" and ARM_MIRROR[i]:
                lo, hi = -hi, -lo
            child = f"{prefix}_LINK{i}"
            w.revolute(
                f"{prefix}_JOINT{i}",
                parent,
                child,
                origins[i],
                ARM_AXES[i],
                (lo, hi),
                round(ETA * ARM_N[i] * ARM_TAU_M[i]),
                round(MOTOR_SPEED / ARM_N[i], 1),
            )
            w.link(child, solids[i], "blue" if i in (2, 3) else "grey")
            if i == 5:
                w.fixed(f"{low}_wrist_ft", child, (0, 0, WRIST_FT_Z), comment="6-axis F/T sensor at the wrist")
                w.fixed(f"{low}_gripper", child, GRIPPER_TCP, comment="grasp point between the fingers")
            parent = child
    w("</robot>")
    return "\n".join(w.lines) + "\n"


def main():
    text = build()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
