#!/usr/bin/env python3
"""Independent physics check: replay a walkvision walking motion in MuJoCo.

The motion (`walkvision walk --out DIR` -> DIR/trajectory.csv, one row per 5 ms tick) is
replayed on the URDF model with a free-floating base, a flat floor and stiff joint
position servos. Nothing from walkvision's dynamics is used: only the joint-angle
trajectory (and the planned base pose, for the initial state and for comparison).

Usage:
  python3 tools/replay_mujoco.py --traj /tmp/w1/trajectory.csv [--footsteps FILE]
      [--urdf robots/hrp2/hrp2.urdf] [--armature robots/hrp2/armature.toml | --no-armature]
      [--kp 30000] [--kv 1000] [--kp-arm 2000] [--kv-arm 40] [--friction 1.0]
      [--timestep 0.001] [--hold 2.0] [--solref "0.005 1"] [--effort-limits]
      [--out /tmp/replay/run] [--save-mjcf FILE]
  python3 tools/replay_mujoco.py --traj FILE --inverse-zmp   # MuJoCo inverse-dynamics ZMP
  python3 tools/replay_mujoco.py --traj FILE --plan-check    # kinematic check of the feet
See tools/README_replay.md for the results and their reading.

Model building:
  * a temp copy of the URDF gets a <mujoco><compiler .../></mujoco> element
    (discardvisual=true: only the URDF <collision> geometry is kept; fusestatic=false so
    the fixed frames r_sole / l_sole survive as bodies; balanceinertia=true);
  * MuJoCo's URDF importer gives an MJCF (mj_saveLastXML), which is edited: <freejoint/> on
    BODY, a floor plane (friction --friction), one <position> actuator per actuated joint
    (kp, kv; arms/head/grippers get --kp-arm/--kv-arm), joint armature from armature.toml,
    timestep, integrator implicitfast (the kv damping is integrated implicitly);
  * robot geoms collide only with the floor (contype=1, conaffinity=0 on the robot);
    self-collisions between links are not modelled;
  * the importer's actuatorfrcrange (from URDF <limit effort>) is removed unless
    --effort-limits is given.

Servo law: ctrl = q_ref + (kv/kp) qd_ref, so the actuator force is
  kp (q_ref - q) + kv (qd_ref - qd),
with q_ref linearly interpolated between the 5 ms rows and qd_ref the slope of that
segment. After the last row the last row is held for --hold seconds.

Measurements (printed and written to OUT/summary.json, OUT/log.csv):
  * fell: base height < 0.45 m or torso (BODY) tilt > 30 deg at any time (first time given);
  * max tilt of BODY (deg), min base height;
  * base xy error vs the planned base (final and max over the motion);
  * foot slip: xy displacement of each sole centre during each contact phase (sole in
    contact with the floor with normal force > 20 N), max over phases; and final sole
    positions vs the last planned footsteps (footsteps.csv beside the trajectory);
  * joint tracking error (max |q - q_ref|), peak actuator torque per joint vs URDF effort;
  * CoP of the floor contacts vs the CSV's planned multibody ZMP (raw and 50 ms average);
  * first floor contact of a link other than the feet.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import sys
import tempfile
import tomllib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_traj(path):
    with open(path) as f:
        rd = csv.reader(f)
        header = [h.strip() for h in next(rd)]
        rows = [r for r in rd if r]
    idx = {h: i for i, h in enumerate(header)}
    num_cols = [h for h in header if h != "support"]
    data = np.array([[float(r[idx[h]]) for h in num_cols] for r in rows])
    cols = {h: data[:, i] for i, h in enumerate(num_cols)}
    support = [r[idx["support"]].strip() for r in rows] if "support" in idx else None
    joints = header[8:header.index("com_x")]
    return cols, joints, support


def load_footsteps(path):
    """Last planned sole-centre position per foot from footsteps.csv."""
    last = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            last[r["foot"]] = (float(r["x"]), float(r["y"]))
    return last


def build_model(urdf, armature, kp, kv, kp_arm, kv_arm, friction, timestep, save_mjcf,
                hang=False, effort_limits=False, solref=None):
    src = open(urdf).read()
    comp = ('<mujoco><compiler discardvisual="true" fusestatic="false" '
            'balanceinertia="true" strippath="false"/></mujoco>')
    src = re.sub(r"(<robot[^>]*>)", r"\1" + comp, src, count=1)
    with tempfile.TemporaryDirectory() as td:
        p = os.path.join(td, "robot.urdf")
        open(p, "w").write(src)
        mujoco.MjModel.from_xml_path(p)
        mj = os.path.join(td, "robot.xml")
        mujoco.mj_saveLastXML(mj, mujoco.MjModel.from_xml_path(p))
        tree = ET.parse(mj)
    root = tree.getroot()
    # effort limits from the URDF, for the report only
    effort = {}
    for j in ET.fromstring(open(urdf).read()).iter("joint"):
        lim = j.find("limit")
        if lim is not None and j.get("type") in ("revolute", "continuous", "prismatic"):
            effort[j.get("name")] = float(lim.get("effort", "nan"))

    opt = root.find("option")
    if opt is None:
        opt = ET.SubElement(root, "option")
    opt.set("timestep", str(timestep))
    opt.set("integrator", "implicitfast")
    opt.set("gravity", "0 0 -9.81")
    wb = root.find("worldbody")
    body = None
    for b in wb.iter("body"):
        if b.get("name") == "BODY":
            body = b
            break
    if body is None:
        sys.exit("no BODY body in the converted model")
    if hang:
        # diagnostic: base welded 1 m above the floor (no freejoint)
        body.set("pos", "0 0 1.6487019")
    elif body.find("freejoint") is None and body.find("joint") is None:
        body.insert(0, ET.Element("freejoint", name="root"))
    for g in wb.iter("geom"):
        g.set("contype", "1")
        g.set("conaffinity", "0")
        g.set("condim", "3")
        g.set("friction", f"{friction} 0.005 0.0001")
    floor = ET.Element("geom", name="floor", type="plane", size="0 0 1",
                       pos="0 0 0", contype="1", conaffinity="1", condim="3",
                       friction=f"{friction} 0.005 0.0001")
    if solref:
        floor.set("solref", solref)
        floor.set("solimp", "0.95 0.99 0.001")
    wb.insert(0, floor)
    # armature
    arm = {}
    if armature:
        at = tomllib.load(open(armature, "rb"))
        if at.get("enabled", True):
            arm = {k: float(v["armature"]) for k, v in at["joints"].items()}
    jnames = []
    for j in wb.iter("joint"):
        n = j.get("name")
        jnames.append(n)
        j.set("armature", str(arm.get(n, 0.0)))
        j.set("damping", "0")
        j.set("frictionloss", "0")
        # MuJoCo's URDF importer turns <limit effort> into actuatorfrcrange (a clamp of
        # the joint torque); an ideal stiff servo has none unless asked for
        if not effort_limits and "actuatorfrcrange" in j.attrib:
            del j.attrib["actuatorfrcrange"]
    act = root.find("actuator")
    if act is None:
        act = ET.SubElement(root, "actuator")
    gains = {}
    for n in jnames:
        leg = n.startswith("RLEG") or n.startswith("LLEG") or n.startswith("CHEST")
        k, d = (kp, kv) if leg else (kp_arm, kv_arm)
        gains[n] = (k, d)
        ET.SubElement(act, "position", name=n, joint=n, kp=str(k), kv=str(d),
                      ctrllimited="false", forcelimited="false")
    xml = ET.tostring(root, encoding="unicode")
    if save_mjcf:
        open(save_mjcf, "w").write(xml)
    model = mujoco.MjModel.from_xml_string(xml)
    return model, gains, effort


def cop_stats(err, ss, dt):
    """CoP - planned ZMP statistics (m), raw 1 kHz and 50 ms moving average.

    The raw CoP of a stiff position-servoed robot on a compliant contact rocks at high
    frequency (a 0.1 deg torso oscillation at 10 Hz already moves the CoP by decimetres),
    so the low-passed figure is the one to compare with the plan."""
    if len(err) == 0:
        return None
    out = {}
    w = max(1, int(round(0.05 / dt)))
    kern = np.ones(w) / w
    filt = np.stack([np.convolve(err[:, c], kern, mode="same") for c in (0, 1)], axis=1)
    for name, e in (("raw", err), ("avg50ms", filt)):
        for sel_name, sel in (("all", np.ones(len(e), bool)), ("single_support", ss)):
            if not sel.any():
                continue
            x = np.abs(e[sel])
            out[f"{name}_{sel_name}"] = {
                "max_x": float(x[:, 0].max()), "max_y": float(x[:, 1].max()),
                "rms_x": float(np.sqrt((x[:, 0] ** 2).mean())),
                "rms_y": float(np.sqrt((x[:, 1] ** 2).mean()))}
    return out


def quat_tilt_deg(q):
    w, x, y, z = q
    # body z axis in world: third column of R
    zz = 1.0 - 2.0 * (x * x + y * y)
    return math.degrees(math.acos(max(-1.0, min(1.0, zz))))


def run(args):
    cols, joints, support = load_traj(args.traj)
    t_rows = cols["t"]
    n_rows = len(t_rows)
    dt_row = float(t_rows[1] - t_rows[0])
    model, gains, effort = build_model(
        args.urdf, None if args.no_armature else args.armature, args.kp, args.kv,
        args.kp_arm, args.kv_arm, args.friction, args.timestep, args.save_mjcf,
        hang=args.hang, effort_limits=args.effort_limits, solref=args.solref)
    data = mujoco.MjData(model)

    # index maps
    qadr = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
                     for n in joints])
    aid = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in joints])
    if (aid < 0).any():
        sys.exit("joint of the trajectory missing in the model")
    kp_v = np.array([gains[n][0] for n in joints])
    kv_v = np.array([gains[n][1] for n in joints])
    Q = np.stack([cols[n] for n in joints], axis=1)  # n_rows x nj
    base_p = np.stack([cols["base_x"], cols["base_y"], cols["base_z"]], axis=1)
    base_q = np.stack([cols["base_qw"], cols["base_qx"], cols["base_qy"], cols["base_qz"]], axis=1)
    zmp_plan = np.stack([cols["zmp_x"], cols["zmp_y"]], axis=1)
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "BODY")
    sole_bid = {f: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, s)
                for f, s in (("right", "r_sole"), ("left", "l_sole"))}
    foot_bid = {f: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, s)
                for f, s in (("right", "RLEG_LINK5"), ("left", "LLEG_LINK5"))}
    floor_gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")

    # initial state: first row, zero velocity
    if args.hang:
        # no free joint: qpos holds the joints only; the base-pose entries below are
        # replaced by the welded pose for the measurements
        pass
    else:
        data.qpos[0:3] = base_p[0]
        data.qpos[3:7] = base_q[0]
    data.qpos[qadr] = Q[0]
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)

    T_motion = float(t_rows[-1])
    T_end = T_motion + args.hold
    n_steps = int(round(T_end / args.timestep))
    f6 = np.zeros(6)

    fell_t = None
    max_tilt = 0.0
    min_z = 1e9
    max_base_xy_err = 0.0
    max_track = np.zeros(len(joints))
    peak_tau = np.zeros(len(joints))
    in_contact = {"right": False, "left": False}
    phase_start = {"right": None, "left": None}
    slips = {"right": [], "left": []}
    max_fz_total = 0.0
    log = []
    cop_err = []
    cop_err_ss = []
    first_other_contact = None
    errlog = []
    log_every = max(1, int(round(0.01 / args.timestep)))

    for k in range(n_steps + 1):
        t = k * args.timestep
        # reference at time t
        if t < T_motion:
            s = t / dt_row
            i = min(int(s), n_rows - 2)
            a = s - i
            qref = (1 - a) * Q[i] + a * Q[i + 1]
            qdref = (Q[i + 1] - Q[i]) / dt_row
            pref = (1 - a) * base_p[i] + a * base_p[i + 1]
            row = i if a < 0.5 else i + 1
        else:
            qref = Q[-1]
            qdref = np.zeros(len(joints))
            pref = base_p[-1]
            row = n_rows - 1
        data.ctrl[aid] = qref + (kv_v / kp_v) * qdref

        # measurements on the current state
        z = float(data.xpos[bid][2])
        tilt = quat_tilt_deg(data.xquat[bid])
        max_tilt = max(max_tilt, tilt)
        min_z = min(min_z, z)
        exy = float(np.linalg.norm(data.xpos[bid][0:2] - pref[0:2]))
        if fell_t is None:
            max_base_xy_err = max(max_base_xy_err, exy)
        if fell_t is None and (z < 0.45 or tilt > 30.0):
            fell_t = t
        if fell_t is None and k > 0:
            max_track = np.maximum(max_track, np.abs(data.qpos[qadr] - qref))
            peak_tau = np.maximum(peak_tau, np.abs(data.actuator_force[aid]))
        # contact normal force per foot
        fz = {"right": 0.0, "left": 0.0}
        cop_num = np.zeros(2)
        cop_den = 0.0
        other_contact = False
        for c_i in range(data.ncon):
            c = data.contact[c_i]
            g1, g2 = c.geom1, c.geom2
            other = g2 if g1 == floor_gid else (g1 if g2 == floor_gid else None)
            if other is None:
                continue
            b = model.geom_bodyid[other]
            mujoco.mj_contactForce(model, data, c_i, f6)
            # flat floor: contact normal = world z, so f6[0] is the vertical force and the
            # CoP (= ZMP on a flat floor) is the f_z-weighted mean of the contact points
            cop_num += f6[0] * c.pos[0:2]
            cop_den += f6[0]
            hit_foot = False
            for f in ("right", "left"):
                if b == foot_bid[f]:
                    fz[f] += f6[0]
                    hit_foot = True
            if not hit_foot and f6[0] > 1.0:
                other_contact = True
        if other_contact and fell_t is None and first_other_contact is None:
            first_other_contact = t
        if t < T_motion and cop_den > args.contact_threshold and fell_t is None and k > 0:
            zref = np.array([(1 - a) * zmp_plan[i, 0] + a * zmp_plan[i + 1, 0],
                             (1 - a) * zmp_plan[i, 1] + a * zmp_plan[i + 1, 1]])
            cop_err.append(cop_num / cop_den - zref)
            cop_err_ss.append(support is not None and support[row] in ("left", "right"))
        max_fz_total = max(max_fz_total, fz["right"] + fz["left"])
        for f in ("right", "left"):
            pos = data.xpos[sole_bid[f]][0:2].copy()
            now = fz[f] > args.contact_threshold
            if now and not in_contact[f]:
                phase_start[f] = pos
            if in_contact[f] and not now and fell_t is None:
                slips[f].append(float(np.linalg.norm(pos - phase_start[f])))
            in_contact[f] = now
        if k % log_every == 0:
            log.append([t, *data.xpos[bid], tilt, pref[0], pref[1], fz["right"], fz["left"],
                        *data.xpos[sole_bid["right"]], *data.xpos[sole_bid["left"]],
                        *data.subtree_com[bid],
                        float(np.max(np.abs(data.qpos[qadr] - qref))),
                        *(cop_num / cop_den if cop_den > 1e-9 else (np.nan, np.nan)),
                        *(zmp_plan[row] if t < T_motion else (np.nan, np.nan))])
            errlog.append([t, *(data.qpos[qadr] - qref), *data.actuator_force[aid]])
        if fell_t is not None and t > fell_t + 0.5:
            break
        mujoco.mj_step(model, data)

    # close open contact phases
    for f in ("right", "left"):
        if in_contact[f] and phase_start[f] is not None:
            pos = data.xpos[sole_bid[f]][0:2]
            slips[f].append(float(np.linalg.norm(pos - phase_start[f])))

    final_xy = data.xpos[bid][0:2].copy()
    planned_xy = base_p[-1, 0:2]
    summary = {
        "trajectory": os.path.abspath(args.traj),
        "motion_s": T_motion,
        "hold_s": args.hold,
        "simulated_s": round(t, 4),
        "timestep": args.timestep,
        "armature": (not args.no_armature),
        "kp_legs_chest": args.kp, "kv_legs_chest": args.kv,
        "kp_arms_head": args.kp_arm, "kv_arms_head": args.kv_arm,
        "friction": args.friction,
        "urdf_effort_limits": args.effort_limits,
        "floor_solref": args.solref or "mujoco default (0.02 1)",
        "fell": fell_t is not None,
        "fell_at_s": fell_t,
        "max_tilt_deg": max_tilt,
        "min_base_z_m": min_z,
        "final_base_xy": final_xy.tolist(),
        "planned_final_base_xy": planned_xy.tolist(),
        "final_base_xy_err_m": float(np.linalg.norm(final_xy - planned_xy)),
        "final_base_z_m": float(data.xpos[bid][2]),
        "planned_final_base_z_m": float(base_p[-1, 2]),
        "final_yaw_deg": math.degrees(2 * math.atan2(data.xquat[bid][3], data.xquat[bid][0])),
        "max_base_xy_err_m": max_base_xy_err,
        "foot_slip_max_m": {f: (max(v) if v else None) for f, v in slips.items()},
        "contact_phases": {f: len(v) for f, v in slips.items()},
        "max_joint_tracking_err_rad": float(max_track.max()),
        "worst_tracking_joint": joints[int(np.argmax(max_track))],
        "peak_torque_Nm": {n: float(x) for n, x in zip(joints, peak_tau)},
        "torque_over_urdf_effort": {n: [float(x), effort.get(n)] for n, x in zip(joints, peak_tau)
                                    if effort.get(n) is not None and x > effort[n]},
        "max_total_normal_force_N": max_fz_total,
        "first_non_foot_floor_contact_s": first_other_contact,
        "cop_vs_planned_zmp_m": cop_stats(np.array(cop_err), np.array(cop_err_ss, bool),
                                          args.timestep),
        "robot_weight_N": float(np.sum(model.body_mass) * 9.81),
    }
    if args.footsteps and os.path.exists(args.footsteps):
        last = load_footsteps(args.footsteps)
        summary["final_sole_xy_err_m"] = {
            f: float(np.linalg.norm(data.xpos[sole_bid[f]][0:2] - np.array(last[f])))
            for f in ("right", "left") if f in last}
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    with open(os.path.join(args.out, "log.csv"), "w") as f:
        w = csv.writer(f)
        w.writerow(["t", "base_x", "base_y", "base_z", "tilt_deg", "plan_base_x", "plan_base_y",
                    "fz_right", "fz_left", "rsole_x", "rsole_y", "rsole_z", "lsole_x", "lsole_y",
                    "lsole_z", "com_x", "com_y", "com_z", "max_track_err", "cop_x", "cop_y",
                    "plan_zmp_x", "plan_zmp_y"])
        for r in log:
            w.writerow([f"{v:.6f}" for v in r])
    with open(os.path.join(args.out, "joints.csv"), "w") as f:
        w = csv.writer(f)
        w.writerow(["t"] + [f"err_{n}" for n in joints] + [f"tau_{n}" for n in joints])
        for r in errlog:
            w.writerow([f"{v:.6f}" for v in r])
    return summary


def inverse_zmp_check(args):
    """ZMP of the planned motion by MuJoCo inverse dynamics (no contacts, no servo).

    q from the rows; v, a by finite differences on the configuration manifold
    (mj_differentiatePos); mj_inverse gives the free-joint generalized force, i.e. the
    external wrench the floor must supply: force F (world frame) at the BODY origin o and
    torque n (BODY frame). With n_w = R n, the ZMP on z = 0 is
        p_x = o_x - (n_w,y + o_z F_x) / F_z,   p_y = o_y + (n_w,x - o_z F_y) / F_z.
    Compared with the zmp_x, zmp_y columns (walkvision's own multibody ZMP)."""
    cols, joints, support = load_traj(args.traj)
    model, _, _ = build_model(args.urdf, None if args.no_armature else args.armature,
                              args.kp, args.kv, args.kp_arm, args.kv_arm, args.friction,
                              args.timestep, None)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    data = mujoco.MjData(model)
    qadr = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
                     for n in joints])
    n = len(cols["t"])
    dt = float(cols["t"][1] - cols["t"][0])
    qs = np.zeros((n, model.nq))
    for k in range(n):
        qs[k, 0:3] = [cols["base_x"][k], cols["base_y"][k], cols["base_z"][k]]
        qs[k, 3:7] = [cols["base_qw"][k], cols["base_qx"][k], cols["base_qy"][k],
                      cols["base_qz"][k]]
        qs[k, qadr] = [cols[j][k] for j in joints]
    dq = np.zeros((n - 1, model.nv))
    for k in range(n - 1):
        mujoco.mj_differentiatePos(model, dq[k], dt, qs[k], qs[k + 1])
    err = []
    ss = []
    zmp = np.zeros((n, 2)) * np.nan
    for k in range(1, n - 1):
        data.qpos[:] = qs[k]
        data.qvel[:] = 0.5 * (dq[k - 1] + dq[k])
        data.qacc[:] = (dq[k] - dq[k - 1]) / dt
        mujoco.mj_inverse(model, data)
        F = data.qfrc_inverse[0:3]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, qs[k, 3:7])
        nw = R.reshape(3, 3) @ data.qfrc_inverse[3:6]
        o = qs[k, 0:3]
        px = o[0] - (nw[1] + o[2] * F[0]) / F[2]
        py = o[1] + (nw[0] - o[2] * F[1]) / F[2]
        zmp[k] = (px, py)
        err.append((px - cols["zmp_x"][k], py - cols["zmp_y"][k]))
        ss.append(support is not None and support[k] in ("left", "right"))
    err = np.abs(np.array(err))
    ss = np.array(ss, bool)
    res = {"trajectory": os.path.abspath(args.traj),
           "mujoco_inverse_zmp_vs_csv_zmp_m": {
               "max_x": float(err[:, 0].max()), "max_y": float(err[:, 1].max()),
               "rms_x": float(np.sqrt((err[:, 0] ** 2).mean())),
               "rms_y": float(np.sqrt((err[:, 1] ** 2).mean())),
               "max_x_single_support": float(err[ss, 0].max()) if ss.any() else None,
               "max_y_single_support": float(err[ss, 1].max()) if ss.any() else None},
           "mujoco_inverse_zmp_vs_zmp_ref_m": {
               "max_x": float(np.nanmax(np.abs(zmp[1:-1, 0] - cols["zmp_ref_x"][1:-1]))),
               "max_y": float(np.nanmax(np.abs(zmp[1:-1, 1] - cols["zmp_ref_y"][1:-1])))},
           "note": "armature does not enter (free-joint rows of M carry none)"}
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "inverse_zmp.json"), "w") as f:
        json.dump(res, f, indent=2)
    with open(os.path.join(args.out, "inverse_zmp.csv"), "w") as f:
        w = csv.writer(f)
        w.writerow(["t", "zmp_mujoco_x", "zmp_mujoco_y", "zmp_csv_x", "zmp_csv_y",
                    "zmp_ref_x", "zmp_ref_y"])
        for k in range(1, n - 1):
            w.writerow([f"{v:.6f}" for v in (cols["t"][k], zmp[k, 0], zmp[k, 1],
                                              cols["zmp_x"][k], cols["zmp_y"][k],
                                              cols["zmp_ref_x"][k], cols["zmp_ref_y"][k])])
    print(json.dumps(res, indent=2))
    return 0


def plan_check(args):
    """Kinematic check of the plan: put each row into the model (mj_kinematics) and report
    the lowest point of each foot's collision boxes, the foot tilt, the sole's vertical
    speed before each touchdown and the largest planned xy speed of a stance sole."""
    cols, joints, _ = load_traj(args.traj)
    model, _, _ = build_model(args.urdf, None, args.kp, args.kv, args.kp_arm, args.kv_arm,
                              args.friction, args.timestep, None)
    data = mujoco.MjData(model)
    qadr = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)]
                     for n in joints])
    fb = {f: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
          for f, b in (("right", "RLEG_LINK5"), ("left", "LLEG_LINK5"))}
    sb = {f: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
          for f, b in (("right", "r_sole"), ("left", "l_sole"))}
    geoms = {f: [g for g in range(model.ngeom) if model.geom_bodyid[g] == fb[f]
                 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX] for f in fb}
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    t = cols["t"]
    n = len(t)
    dt = float(t[1] - t[0])
    low = {f: np.zeros(n) for f in fb}
    sole = {f: np.zeros((n, 3)) for f in fb}
    tilt = {f: np.zeros(n) for f in fb}
    for k in range(n):
        data.qpos[0:3] = [cols["base_x"][k], cols["base_y"][k], cols["base_z"][k]]
        data.qpos[3:7] = [cols["base_qw"][k], cols["base_qx"][k], cols["base_qy"][k],
                          cols["base_qz"][k]]
        data.qpos[qadr] = [cols[j][k] for j in joints]
        mujoco.mj_kinematics(model, data)
        for f in fb:
            zs = [((data.geom_xpos[g] + (corners * model.geom_size[g])
                    @ data.geom_xmat[g].reshape(3, 3).T)[:, 2]).min() for g in geoms[f]]
            low[f][k] = min(zs)
            sole[f][k] = data.xpos[sb[f]]
            tilt[f][k] = quat_tilt_deg(data.xquat[fb[f]])
    res = {"trajectory": os.path.abspath(args.traj)}
    for f in fb:
        air = low[f] > 5e-4
        stance = ~air
        v = np.linalg.norm(np.diff(sole[f][:, 0:2], axis=0), axis=1) / dt
        vz = np.diff(sole[f][:, 2]) / dt
        tds = [{"t": float(t[k]), "sole_vz_before_m_s": float(vz[k - 2])}
               for k in range(2, n) if air[k - 1] and not air[k]]
        res[f] = {"min_lowest_point_z_m": float(low[f].min()),
                  "max_foot_tilt_deg": float(tilt[f].max()),
                  "max_stance_sole_xy_speed_m_s": float(v[stance[1:] & stance[:-1]].max()),
                  "touchdowns": tds}
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "plan_check.json"), "w") as fh:
        json.dump(res, fh, indent=2)
    print(json.dumps(res, indent=2))
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--traj", required=True)
    ap.add_argument("--footsteps", default=None,
                    help="footsteps.csv (default: beside the trajectory)")
    ap.add_argument("--urdf", default=os.path.join(ROOT, "robots/hrp2/hrp2.urdf"))
    ap.add_argument("--armature", default=os.path.join(ROOT, "robots/hrp2/armature.toml"))
    ap.add_argument("--no-armature", action="store_true")
    ap.add_argument("--kp", type=float, default=30000.0)
    ap.add_argument("--kv", type=float, default=1000.0)
    ap.add_argument("--kp-arm", type=float, default=2000.0)
    ap.add_argument("--kv-arm", type=float, default=40.0)
    ap.add_argument("--friction", type=float, default=1.0)
    ap.add_argument("--timestep", type=float, default=0.001)
    ap.add_argument("--hold", type=float, default=2.0)
    ap.add_argument("--contact-threshold", type=float, default=20.0)
    ap.add_argument("--out", default="/tmp/replay/run")
    ap.add_argument("--save-mjcf", default=None)
    ap.add_argument("--solref", default=None,
                    help="floor contact solref, e.g. '0.005 1' (with solimp 0.95 0.99 0.001); "
                         "default: MuJoCo's (0.02 1, solimp 0.9 0.95 0.001)")
    ap.add_argument("--effort-limits", action="store_true",
                    help="clamp each joint torque to the URDF <limit effort> (MuJoCo "
                         "actuatorfrcrange); default: unlimited servo torque")
    ap.add_argument("--hang", action="store_true",
                    help="diagnostic: weld BODY 1 m above the floor (joint tracking only; "
                         "the fall/base figures are then meaningless)")
    ap.add_argument("--inverse-zmp", action="store_true",
                    help="no simulation: ZMP of the planned motion by MuJoCo inverse "
                         "dynamics, compared with the CSV's zmp columns")
    ap.add_argument("--plan-check", action="store_true",
                    help="no simulation: kinematic check of the planned feet (floor "
                         "penetration, tilt, stance-sole motion, touchdown speed)")
    args = ap.parse_args()
    if args.plan_check:
        return plan_check(args)
    if args.inverse_zmp:
        return inverse_zmp_check(args)
    if args.footsteps is None:
        args.footsteps = os.path.join(os.path.dirname(os.path.abspath(args.traj)), "footsteps.csv")
    s = run(args)
    short = {k: v for k, v in s.items() if k not in ("peak_torque_Nm",)}
    print(json.dumps(short, indent=2))
    print(f"RESULT: {'FELL at t=%.3f s' % s['fell_at_s'] if s['fell'] else 'walked, did not fall'}"
          f"; final base xy err {s['final_base_xy_err_m']:.4f} m; max tilt {s['max_tilt_deg']:.2f} deg")
    return 1 if s["fell"] else 0


if __name__ == "__main__":
    sys.exit(main())
