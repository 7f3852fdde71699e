#!/usr/bin/env python3
"""Cross-check robots/hrp2/ with Pinocchio (`pip install pin numpy`).

    python3 tools/check_hrp2.py [path/to/hrp2.urdf]

Loads the URDF with a free-flyer, sets the half-sitting posture from half_sitting.toml
(joints looked up by name) and prints: total mass, CoM at half-sitting relative to the
sole plane and to the ankle midpoint, waist height above r_sole, ankle x offset relative
to the hip, the joint order (depth-first, children in file order, which is the project's
convention; Pinocchio's own order is printed too, as urdfdom sorts sibling joints by
name), inertia validity, the frames, the armature file, and static single-support
torques against the effort limits. Exits non-zero if a check fails.
"""

from __future__ import annotations

import math
import pathlib
import sys
import tomllib
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

ROOT = pathlib.Path(__file__).resolve().parent.parent
URDF = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "robots" / "hrp2" / "hrp2.urdf"
POSTURE = URDF.parent / "half_sitting.toml"
ARMATURE = URDF.parent / "armature.toml"

EXPECTED = (
    [f"RLEG_JOINT{i}" for i in range(6)]
    + [f"LLEG_JOINT{i}" for i in range(6)]
    + ["CHEST_JOINT0", "CHEST_JOINT1", "HEAD_JOINT0", "HEAD_JOINT1"]
    + [f"RARM_JOINT{i}" for i in range(7)]
    + [f"LARM_JOINT{i}" for i in range(7)]
)
FRAMES = [
    "r_sole", "l_sole", "r_ankle_ft", "l_ankle_ft", "r_wrist_ft", "l_wrist_ft",
    "r_gripper", "l_gripper", "imu", "camera_left", "camera_right",
]

failures: list[str] = []


def check(cond: bool, what: str) -> None:
    print(f"  [{'ok' if cond else 'FAIL'}] {what}")
    if not cond:
        failures.append(what)


def file_order_joints(path: pathlib.Path) -> list[str]:
    """Movable joints in depth-first order with children in file order."""
    root = ET.parse(path).getroot()
    joints = root.findall("joint")
    children: dict[str, list[ET.Element]] = {}
    child_links = set()
    for j in joints:
        children.setdefault(j.find("parent").get("link"), []).append(j)
        child_links.add(j.find("child").get("link"))
    roots = [l.get("name") for l in root.findall("link") if l.get("name") not in child_links]
    assert len(roots) == 1, roots
    order: list[str] = []

    def visit(link: str) -> None:
        for j in children.get(link, []):
            if j.get("type") != "fixed":
                order.append(j.get("name"))
            visit(j.find("child").get("link"))

    visit(roots[0])
    return order


def main() -> int:
    model = pin.buildModelFromUrdf(str(URDF), pin.JointModelFreeFlyer())
    data = model.createData()
    print(f"model {model.name}: nq = {model.nq}, nv = {model.nv}, njoints = {model.njoints - 2} + free-flyer")

    print("joint order")
    order = file_order_joints(URDF)
    check(order == EXPECTED, "depth-first file order = RLEG0..5, LLEG0..5, CHEST0,1, HEAD0,1, RARM0..6, LARM0..6")
    pin_order = list(model.names)[2:]
    print(f"  (Pinocchio's own order, siblings sorted by name: {pin_order[0]}, {pin_order[2]}, ... {pin_order[-1]})")
    check(sorted(pin_order) == sorted(EXPECTED), "Pinocchio finds the same 30 revolute joints")
    check(all(model.joints[model.getJointId(n)].shortname() in
              ("JointModelRX", "JointModelRY", "JointModelRZ") for n in EXPECTED), "all 30 are revolute about x, y or z")

    print("inertias")
    total = sum(model.inertias[i].mass for i in range(1, model.njoints))
    ok = True
    for i in range(1, model.njoints):
        I = model.inertias[i]
        ev = np.linalg.eigvalsh(I.inertia)
        if I.mass <= 0 or ev.min() <= 0 or ev[0] + ev[1] < ev[2] - 1e-12:
            ok = False
            print(f"    bad inertia at {model.names[i]}: m = {I.mass}, eig = {ev}")
    check(ok, "every body: mass > 0, inertia positive definite, triangle inequality")
    print(f"  total mass = {total:.4f} kg")
    check(abs(total - 58.0) <= 0.1, "total mass 58 +/- 0.1 kg")

    post = tomllib.loads(POSTURE.read_text())["posture"]
    q = pin.neutral(model)
    q[0:3] = post["base"]["position"]
    w, x, y, z = post["base"]["orientation"]
    q[3:7] = [x, y, z, w]  # Pinocchio stores (x, y, z, w)
    for name, val in post["joints"].items():
        check_name = model.existJointName(name)
        if not check_name:
            failures.append(f"unknown joint {name} in {POSTURE.name}")
            continue
        q[model.joints[model.getJointId(name)].idx_q] = val
    for name in EXPECTED:
        jid = model.getJointId(name)
        v = q[model.joints[jid].idx_q]
        lo, hi = model.lowerPositionLimit[model.joints[jid].idx_q], model.upperPositionLimit[model.joints[jid].idx_q]
        if not lo <= v <= hi:
            failures.append(f"half-sitting {name} = {v} outside [{lo}, {hi}]")

    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    com = pin.centerOfMass(model, data, q)

    def frame(n: str) -> pin.SE3:
        return data.oMf[model.getFrameId(n)]

    print("frames")
    check(all(model.existFrame(n) for n in FRAMES), "frames " + ", ".join(FRAMES))

    print("half-sitting")
    waist = data.oMi[1].translation
    rs, ls = frame("r_sole").translation, frame("l_sole").translation
    ra, la = frame("r_ankle_ft").translation, frame("l_ankle_ft").translation
    rhip = data.oMi[model.getJointId("RLEG_JOINT2")].translation
    lhip = data.oMi[model.getJointId("LLEG_JOINT2")].translation
    hp, kn = post["joints"]["RLEG_JOINT2"], post["joints"]["RLEG_JOINT3"]
    h_formula = 0.3 * math.cos(hp) + 0.3 * math.cos(hp + kn) + 0.105
    dx_formula = 0.3 * math.sin(-hp) - 0.3 * math.sin(hp + kn)
    height = waist[2] - rs[2]
    dx = ra[0] - rhip[0]
    print(f"  waist origin above r_sole  = {height:.10f} m (formula with these angles {h_formula:.10f})")
    print(f"  ankle x offset from hip    = {dx:.10f} m (formula {dx_formula:.10f})")
    check(abs(height - h_formula) < 1e-12 and abs(height - 0.6487019) < 2e-7, "waist height = 0.6487019 m")
    check(abs(dx - dx_formula) < 1e-12 and abs(dx - 0.0094904) < 1e-7, "ankle 0.0094904 m ahead of the hip")
    check(abs(ls[0] - rs[0]) < 1e-12 and abs(ls[2] - rs[2]) < 1e-12 and abs(ls[1] + rs[1]) < 1e-12, "soles symmetric")
    check(abs(rs[2]) < 2e-7 and abs(ls[2]) < 2e-7, "with base z = 0.6487019 the soles are on z = 0")
    check(np.allclose(frame("r_sole").rotation, np.eye(3), atol=1e-6), "feet flat")
    check(abs(lhip[1] - rhip[1] - 0.19) < 1e-12 and abs(la[1] - ra[1] - 0.19) < 1e-12, "step width 0.19 m")
    mid = 0.5 * (ra + la)
    print(f"  r_sole = {np.round(rs, 6)}, r_ankle = {np.round(ra, 6)}")
    print(f"  CoM (world)                = [{com[0]:.5f}, {com[1]:.5f}, {com[2]:.5f}] m")
    print(f"  CoM above the sole plane   = {com[2] - rs[2]:.5f} m")
    print(f"  CoM x - ankle midpoint x   = {com[0] - mid[0]:+.5f} m, CoM y = {com[1]:+.2e} m")
    print(f"  CoM above the waist origin = {com[2] - waist[2]:.5f} m")
    check(0.800 <= com[2] - rs[2] <= 0.814, "CoM height 0.800-0.814 m above the soles")
    check(abs(com[0] - mid[0]) <= 0.01, "CoM x within 1 cm of the ankle midpoint")
    check(abs(com[1]) <= 1e-9, "CoM y = 0")

    # Cameras: baseline and pitch.
    cl, cr = frame("camera_left"), frame("camera_right")
    check(abs(np.linalg.norm(cl.translation - cr.translation) - 0.144) < 1e-12, "stereo baseline 0.144 m")
    fwd = cl.rotation[:, 0]
    check(abs(math.degrees(math.asin(-fwd[2])) - 10.0) < 1e-9, "cameras pitched down 10 deg (x forward)")

    # Sole boxes: exactly 0.2172 x 0.138 with the bottom face on the sole plane.
    root = ET.parse(URDF).getroot()
    for side in ("R", "L"):
        link = root.find(f"link[@name='{side}LEG_LINK5']")
        boxes = [c for c in link.findall("collision") if c.find("geometry/box") is not None]
        sole = boxes[0]
        size = [float(s) for s in sole.find("geometry/box").get("size").split()]
        xyz = [float(s) for s in sole.find("origin").get("xyz").split()]
        bottom = xyz[2] - size[2] / 2
        sole_frame = frame(f"{side.lower()}_sole")
        check(size[0] == 0.2172 and size[1] == 0.138 and abs(bottom + 0.105) < 1e-12, f"{side} sole box 0.2172 x 0.138, bottom on the sole plane")
        ankle = frame(f"{side.lower()}_ankle_ft").translation
        centre_world = ankle + np.array(xyz[:2] + [-0.105])
        check(np.allclose(centre_world, sole_frame.translation, atol=1e-12), f"{side} sole frame at the sole box centre")

    print("armature")
    if ARMATURE.exists():
        arm = tomllib.loads(ARMATURE.read_text())
        jt = arm.get("joints", {})
        check(set(jt) == set(EXPECTED), "armature.toml lists the 30 joints")
        check(all(abs(v["armature"] - v["gear_ratio"] ** 2 * v["rotor_inertia"]) <= 1e-9 * max(1.0, v["armature"]) for v in jt.values()),
              "armature = gear_ratio^2 * rotor_inertia")
        print(f"  enabled = {arm.get('enabled')}; e.g. RLEG_JOINT3: {jt['RLEG_JOINT3']['armature']} kg m^2")
    else:
        print("  (no armature.toml)")

    # Static torques: whole weight on the right foot, ZMP at the sole's corners, CoM
    # vertical force only (tau = J^T f at the contact point, joint part, support leg).
    print("static single support on r_sole (weight through a sole corner), |tau| / effort limit")
    weight = total * 9.81
    fid = model.getFrameId("r_sole")
    pin.computeJointJacobians(model, data, q)
    worst: dict[str, float] = {}
    for cx in (-0.1086, 0.1086):
        for cy in (-0.069, 0.069):
            p = pin.SE3(np.eye(3), np.array([cx, cy, 0.0]))
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            # Point jacobian of the corner: v_p = v_o + w x (p - o)
            r = data.oMf[fid].rotation @ p.translation
            Jp = J[:3] - pin.skew(r) @ J[3:]
            tau = Jp.T @ np.array([0.0, 0.0, weight])
            for i in range(6):
                n = f"RLEG_JOINT{i}"
                jid = model.getJointId(n)
                t = abs(tau[model.joints[jid].idx_v])
                worst[n] = max(worst.get(n, 0.0), t)
    for n, t in worst.items():
        lim = model.effortLimit[model.joints[model.getJointId(n)].idx_v]
        print(f"  {n}: {t:6.1f} N m / {lim:6.1f} N m")
        if t > lim:
            failures.append(f"static torque {n} {t:.1f} > {lim:.1f}")

    print()
    if failures:
        print(f"FAILED: {len(failures)} check(s): " + "; ".join(failures))
        return 1
    print("all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
