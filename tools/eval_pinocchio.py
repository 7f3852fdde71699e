#!/usr/bin/env python3
"""Independent cross-check of `walkvision model eval` with Pinocchio.

Modes:

  eval URDF STATES.json [--fixed-base] [--no-armature]
      Compute, with Pinocchio, the same JSON as `walkvision model eval` and print it.
  random URDF --count N [--seed S] [--fixed-base] [--out STATES.json]
      Write N random states (joints within their limits, random base pose and
      world-frame base velocities/accelerations, random joint rates).
  compare URDF [--states STATES.json | --count N --seed S] [--walkvision BIN]
          [--fixed-base] [--no-armature] [--tol 1e-8]
      Run `walkvision model eval` and this script's `eval` on the same states and report the
      largest absolute difference per quantity. Exit status 1 if one exceeds --tol.
  collection [DIR] [--walkvision BIN] [--count N] [--seed S] [--tol 1e-8] [--fixed-base-too]
      Every *.urdf under DIR (default: the robots directory of the pip-installed
      `example-robot-data`): does Pinocchio load it, does `walkvision model inspect` (and
      with how many warnings), and the largest absolute difference of FK (link poses), RNEA
      (joint torques and base wrench/ZMP), CRBA (mass matrix), ABA (passive accelerations)
      and CoM (mass, CoM, CoM velocity) over N random states, with a free-flyer root (what
      walkvision gives every URDF by default), and with --fixed-base-too also welded (what
      `--fixed-base` gives a fixed-base arm). Prints a table and exits 1 if a file that
      Pinocchio loads fails to load in walkvision or differs by more than --tol.

Conventions (those of walkvision, see ARCHITECTURE.md): quaternions (w, x, y, z) in the
files; the base quantities are those of the root link's origin in the world frame, the
accelerations the time derivatives of the world-frame velocities. Pinocchio wants the
free-flyer velocity in the root frame and its spatial acceleration, so

    v_local = R^T v_w,   w_local = R^T w_w,
    a_local = R^T (a_w - w_w x v_w),   alpha_local = R^T alpha_w,

and the script checks this conversion numerically: Pinocchio's classical acceleration of the
root frame (LOCAL_WORLD_ALIGNED) must give back (a_w, alpha_w), its velocity (v_w, w_w).

Differences from Pinocchio's own conventions, handled explicitly here:
  * continuous joints have nq = 2 (cos, sin) in Pinocchio and one angle in walkvision;
  * the free-flyer quaternion is (x, y, z, w) in Pinocchio's q;
  * with a fixed base, Pinocchio stores the root link's inertia in model.inertias[0] but
    leaves it out of computeTotalMass/centerOfMass; walkvision counts it (it is part of the
    robot), so the mass, CoM and base reaction computed here add it back;
  * the armature (from armature.toml beside the URDF) enters the torques as armature * a,
    added here explicitly (Pinocchio's own model.armature is left at zero);
  * Pinocchio orders sibling joints by name (urdfdom), walkvision in file order: everything
    is compared by name (the mass matrix and accelerations by velocity-coordinate name:
    the joint name, `root_joint.vx` ... `root_joint.wz` for the free-flyer);
  * Pinocchio's crba fills the upper triangle only: it is symmetrised here;
  * passive_acceleration is ABA with zero joint torques; `null` on both sides when the mass
    matrix has no Cholesky factor (a singular model: a massless leaf on a movable joint);
    its error is |ours - theirs| / max(1, |theirs|) (absolute below 1, relative above).

Requires `pip install pin numpy` (Python >= 3.11 for tomllib).
"""

import argparse
import glob
import importlib.metadata
import json
import math
import os
import random
import subprocess
import sys
import tempfile
import time
import tomllib
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

GRAVITY = np.array([0.0, 0.0, -9.81])


def build(urdf, fixed_base):
    if fixed_base:
        model = pin.buildModelFromUrdf(urdf)
    else:
        model = pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer())
    model.gravity.linear = GRAVITY
    return model


def urdf_links_and_joints(urdf):
    """Link names and {joint name: type} straight from the XML (independent of Pinocchio)."""
    root = ET.parse(urdf).getroot()
    links = [l.get("name") for l in root.findall("link")]
    joints = {j.get("name"): j.get("type") for j in root.findall("joint")}
    return links, joints


def armature_of(urdf, model, enabled):
    """armature per velocity index, from armature.toml beside the URDF."""
    arm = np.zeros(model.nv)
    path = os.path.join(os.path.dirname(os.path.abspath(urdf)), "armature.toml")
    if not enabled or not os.path.isfile(path):
        return arm
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    if not doc.get("enabled", True):
        return arm
    for name, d in doc.get("joints", {}).items():
        jid = model.getJointId(name)
        if jid >= model.njoints:
            raise SystemExit(f"armature.toml: unknown joint {name}")
        arm[model.joints[jid].idx_v] = d["gear_ratio"] ** 2 * d["rotor_inertia"]
    return arm


def is_actuated(model, jid):
    return model.joints[jid].nv == 1


def state_to_pin(model, state):
    """(q, v, a) of Pinocchio from a walkvision state, plus the world-frame base motion."""
    q = pin.neutral(model)
    v = np.zeros(model.nv)
    a = np.zeros(model.nv)
    for name, js in state.get("joints", {}).items():
        jid = model.getJointId(name)
        if jid >= model.njoints or not is_actuated(model, jid):
            raise SystemExit(f"unknown joint {name}")
        jm = model.joints[jid]
        x = js.get("q", 0.0)
        if jm.nq == 2:  # continuous: (cos, sin)
            q[jm.idx_q] = math.cos(x)
            q[jm.idx_q + 1] = math.sin(x)
        else:
            q[jm.idx_q] = x
        v[jm.idx_v] = js.get("v", 0.0)
        a[jm.idx_v] = js.get("a", 0.0)
    base = state.get("base")
    world = None
    if base is not None:
        p = np.array(base.get("position", [0.0, 0.0, 0.0]), dtype=float)
        w, x, y, z = base.get("quaternion", [1.0, 0.0, 0.0, 0.0])
        quat = np.array([x, y, z, w], dtype=float)
        quat /= np.linalg.norm(quat)
        R = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
        vw = np.array(base.get("linear_velocity", [0.0] * 3), dtype=float)
        ww = np.array(base.get("angular_velocity", [0.0] * 3), dtype=float)
        aw = np.array(base.get("linear_acceleration", [0.0] * 3), dtype=float)
        alw = np.array(base.get("angular_acceleration", [0.0] * 3), dtype=float)
        q[0:3] = p
        q[3:7] = quat
        v[0:3] = R.T @ vw
        v[3:6] = R.T @ ww
        a[0:3] = R.T @ (aw - np.cross(ww, vw))
        a[3:6] = R.T @ alw
        world = (vw, ww, aw, alw)
    return q, v, a, world


def velocity_names(model):
    names = [""] * model.nv
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        if jm.nv == 6:
            for k, c in enumerate(["vx", "vy", "vz", "wx", "wy", "wz"]):
                names[jm.idx_v + k] = f"{model.names[jid]}.{c}"
        else:
            names[jm.idx_v] = model.names[jid]
    return names


def quat_wxyz(R):
    qq = pin.Quaternion(R)
    qq.normalize()
    c = np.array([qq.w, qq.x, qq.y, qq.z])
    return c


def evaluate(urdf, states, fixed_base=False, armature=True, check_conversion=True):
    model = build(urdf, fixed_base)
    data = model.createData()
    links, _ = urdf_links_and_joints(urdf)
    arm = armature_of(urdf, model, armature)
    i0 = model.inertias[0]
    vnames = velocity_names(model)
    out = []
    max_conv = 0.0
    for state in states:
        q, v, a, world = state_to_pin(model, state)
        # Mass and CoM, with the welded root (inertias[0]) counted.
        pin.centerOfMass(model, data, q, v)
        m_moving = pin.computeTotalMass(model)
        mass = m_moving + i0.mass
        com = (data.com[0] * m_moving + i0.mass * i0.lever) / mass
        vcom = data.vcom[0] * m_moving / mass
        # Links.
        pin.forwardKinematics(model, data, q, v, a)
        pin.updateFramePlacements(model, data)
        link_out = {}
        for name in links:
            fid = model.getFrameId(name, pin.BODY)
            M = data.oMf[fid]
            link_out[name] = {
                "position": M.translation.tolist(),
                "quaternion": quat_wxyz(M.rotation).tolist(),
            }
        if check_conversion and world is not None:
            root = model.frames[model.getFrameId(links_root(model), pin.BODY)]
            fid = model.getFrameId(root.name, pin.BODY)
            lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            vel = pin.getFrameVelocity(model, data, fid, lwa)
            acc = pin.getFrameClassicalAcceleration(model, data, fid, lwa)
            vw, ww, aw, alw = world
            err = max(
                np.abs(vel.linear - vw).max(),
                np.abs(vel.angular - ww).max(),
                np.abs(acc.linear - aw).max(),
                np.abs(acc.angular - alw).max(),
            )
            max_conv = max(max_conv, err)
        # Inverse dynamics.
        tau = pin.rnea(model, data, q, v, a).copy() + arm * a
        torques = {}
        for jid in range(1, model.njoints):
            if is_actuated(model, jid):
                torques[model.names[jid]] = float(tau[model.joints[jid].idx_v])
        # Reaction at the root, world frame, moment about the world origin.
        f0 = pin.Force.Zero()
        for jid in range(1, model.njoints):
            if model.parents[jid] == 0:
                f0 += data.oMi[jid].act(data.f[jid])
        if i0.mass > 0:
            f0 += pin.Force(i0.mass * -GRAVITY, np.cross(i0.lever, i0.mass * -GRAVITY))
        f, n = f0.linear, f0.angular
        z0 = 0.0
        zmp = None
        if f[2] > 1e-9:
            # Moment about p = (px, py, z0): n - p x f; its x, y parts vanish at
            # px = (z0 fx - ny) / fz, py = (nx + z0 fy) / fz.
            zmp = [(z0 * f[0] - n[1]) / f[2], (n[0] + z0 * f[1]) / f[2]]
        # Joint-space inertia (upper triangle from Pinocchio, symmetrised), armature added.
        M = np.array(pin.crba(model, data, q))
        M = np.triu(M) + np.triu(M, 1).T + np.diag(arm)
        mass_matrix = {
            rn: {cn: float(M[r, c]) for c, cn in enumerate(vnames)} for r, rn in enumerate(vnames)
        }
        try:
            np.linalg.cholesky(M)
            saved = model.armature.copy()
            model.armature = arm
            ddq = pin.aba(model, data, q, v, np.zeros(model.nv)).copy()
            model.armature = saved
            passive = {n: float(ddq[k]) for k, n in enumerate(vnames)}
        except np.linalg.LinAlgError:
            passive = None
        out.append(
            {
                "mass": float(mass),
                "com": com.tolist(),
                "com_velocity": vcom.tolist(),
                "links": link_out,
                "joint_torques": torques,
                "zmp": zmp,
                "base_wrench": np.concatenate([f, n]).tolist(),
                "mass_matrix": mass_matrix,
                "passive_acceleration": passive,
            }
        )
    if check_conversion and max_conv > 1e-9:
        raise SystemExit(f"base velocity conversion check failed: max error {max_conv:.3e}")
    return out, max_conv


def links_root(model):
    """Name of the root link (the body frame attached to joint 1 or welded to the universe)."""
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.name != "universe":
            return f.name
    raise SystemExit("no body frame")


def random_states(urdf, count, seed, fixed_base=False):
    model = build(urdf, fixed_base)
    rng = random.Random(seed)
    states = []
    for _ in range(count):
        joints = {}
        for jid in range(1, model.njoints):
            if not is_actuated(model, jid):
                continue
            jm = model.joints[jid]
            if jm.nq == 2:
                lo, hi = -math.pi, math.pi
            else:
                lo = model.lowerPositionLimit[jm.idx_q]
                hi = model.upperPositionLimit[jm.idx_q]
                lo, hi = max(lo, -3.0), min(hi, 3.0)
            joints[model.names[jid]] = {
                "q": rng.uniform(lo, hi),
                "v": rng.uniform(-2.0, 2.0),
                "a": rng.uniform(-5.0, 5.0),
            }
        s = {"joints": joints}
        if not fixed_base:
            qv = [rng.gauss(0, 1) for _ in range(4)]
            nq = math.sqrt(sum(x * x for x in qv))
            s["base"] = {
                "position": [rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.5, 1.0)],
                "quaternion": [x / nq for x in qv],
                "linear_velocity": [rng.uniform(-1, 1) for _ in range(3)],
                "angular_velocity": [rng.uniform(-1, 1) for _ in range(3)],
                "linear_acceleration": [rng.uniform(-3, 3) for _ in range(3)],
                "angular_acceleration": [rng.uniform(-3, 3) for _ in range(3)],
            }
        states.append(s)
    return states


def flatten(x, prefix, out):
    """Flatten nested JSON into {path: number}; quaternions are sign-normalised (w >= 0)."""
    if isinstance(x, dict):
        for k, v in x.items():
            if k == "quaternion" and isinstance(v, list) and v and v[0] < 0:
                v = [-c for c in v]
            flatten(v, f"{prefix}/{k}", out)
    elif isinstance(x, list):
        for i, v in enumerate(x):
            flatten(v, f"{prefix}[{i}]", out)
    else:
        out[prefix] = x


def differences(ours, theirs):
    """({quantity: (max abs error, where)}, keys present on one side only)."""
    a, b = {}, {}
    flatten(ours, "", a)
    flatten(theirs, "", b)
    missing = sorted(set(a) ^ set(b))
    worst = {}
    for k in sorted(set(a) & set(b)):
        x, y = a[k], b[k]
        if x is None or y is None:
            err = 0.0 if x is None and y is None else math.inf
        else:
            err = abs(float(x) - float(y))
            if k.split("/")[1] == "passive_acceleration":
                # Relative beyond 1: near-singular models (iCub's 1e-20 kg m^2 links) have
                # accelerations of 1e5 and more, where 1e-8 absolute is below rounding.
                err /= max(1.0, abs(float(y)))
            if math.isnan(err):
                err = math.inf
        # Group by quantity (state index and link/joint names dropped).
        parts = k.split("/")
        group = parts[1].split("[")[0]
        if group == "links" and len(parts) > 3:
            group += "/" + parts[3].split("[")[0]
        if group not in worst or err > worst[group][0]:
            worst[group] = (err, k)
    return worst, missing, len(a)


def compare(ours, theirs, tol):
    worst, missing, count = differences(ours, theirs)
    if missing:
        print(f"keys present on one side only ({len(missing)}): {missing[:10]}")
    ok = not missing
    print(f"{'quantity':<20} {'max abs error':>14}  where")
    for g, (err, k) in sorted(worst.items()):
        print(f"{g:<20} {err:>14.3e}  {k}")
        ok = ok and err <= tol
    overall = max((e for e, _ in worst.values()), default=0.0)
    print(f"overall max abs error {overall:.3e} over {count} numbers (tolerance {tol:g})")
    return ok


# The table's columns: quantity groups of `differences`.
COLUMNS = {
    "FK": ["links/position", "links/quaternion"],
    "RNEA": ["joint_torques", "base_wrench", "zmp"],
    "CRBA": ["mass_matrix"],
    "ABA": ["passive_acceleration"],
    "CoM": ["mass", "com", "com_velocity"],
}


def collection_dir():
    """The robots directory of the pip-installed example-robot-data."""
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError:
        raise SystemExit("example-robot-data is not installed (pip install example-robot-data)")
    for f in files:
        p = str(f)
        if p.endswith(".urdf") and "/robots/" in p:
            full = str(f.locate())
            return full[: full.index("/robots/") + len("/robots")]
    raise SystemExit("example-robot-data has no robots/*.urdf")


def run_collection(args):
    root = args.dir or collection_dir()
    files = sorted(glob.glob(os.path.join(root, "**", "*.urdf"), recursive=True))
    if not files:
        raise SystemExit(f"no .urdf under {root}")
    modes = [False, True] if args.fixed_base_too else [False]
    t0 = time.time()
    rows = []
    failures = []
    for urdf in files:
        rel = os.path.relpath(urdf, root)
        robot = rel.split(os.sep)[0].removesuffix("_description").removesuffix("_data")
        for fixed in modes:
            row = {"robot": robot, "file": os.path.basename(urdf), "root": "fixed" if fixed else "free"}
            try:
                build(urdf, fixed)
                row["pin"] = "yes"
            except Exception as e:  # noqa: BLE001 (Pinocchio raises plain exceptions)
                row["pin"] = "no"
                row["pin_error"] = str(e).strip().splitlines()[0][:80]
            cmd = [args.walkvision, "model", "inspect", urdf, "--json"]
            if fixed:
                cmd.append("--fixed-base")
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode == 0:
                row["wv"] = "yes"
                row["warnings"] = len(json.loads(res.stdout)["warnings"])
            else:
                row["wv"] = "no"
                row["wv_error"] = res.stderr.strip().splitlines()[-1][:120] if res.stderr else "?"
            if row["pin"] == "yes" and row["wv"] == "no":
                failures.append(f"{rel}: Pinocchio loads it, walkvision does not: {row['wv_error']}")
            if row["pin"] == "yes" and row["wv"] == "yes":
                states = random_states(urdf, args.count, args.seed, fixed)
                with tempfile.TemporaryDirectory() as tmp:
                    spath = os.path.join(tmp, "states.json")
                    with open(spath, "w") as f:
                        json.dump(states, f)
                    cmd = [args.walkvision, "model", "eval", urdf, "--states", spath]
                    if fixed:
                        cmd.append("--fixed-base")
                    res = subprocess.run(cmd, capture_output=True, text=True)
                if res.returncode != 0:
                    failures.append(f"{rel}: model eval failed: {res.stderr.strip()[-200:]}")
                    row["errors"] = {c: math.inf for c in COLUMNS}
                else:
                    ours = json.loads(res.stdout)
                    theirs, _ = evaluate(urdf, states, fixed, True)
                    worst, missing, _ = differences(ours, theirs)
                    if missing:
                        failures.append(f"{rel}: keys on one side only: {missing[:5]}")
                    row["errors"] = {
                        c: max((worst[g][0] for g in gs if g in worst), default=0.0)
                        for c, gs in COLUMNS.items()
                    }
                    row["aba"] = "singular" if theirs[0]["passive_acceleration"] is None else ""
                    for c, e in row["errors"].items():
                        if not e <= args.tol:
                            where = [worst[g][1] for g in COLUMNS[c] if g in worst and worst[g][0] == e]
                            failures.append(f"{rel} ({row['root']}): {c} error {e:.3e} at {where[:1]}")
            rows.append(row)
    # Table.
    head = f"{'robot':<22} {'file':<36} {'root':<5} {'pin':<4} {'wv':<4} {'warn':>4}"
    head += "".join(f" {c:>9}" for c in COLUMNS)
    print(head)
    print("-" * len(head))
    for r in rows:
        line = f"{r['robot'][:22]:<22} {r['file'][:36]:<36} {r['root']:<5} {r['pin']:<4} {r['wv']:<4} "
        line += f"{r.get('warnings', '-'):>4}"
        errs = r.get("errors")
        for c in COLUMNS:
            line += f" {errs[c]:>9.1e}" if errs else f" {'-':>9}"
        if r.get("aba"):
            line += "  (ABA: singular M on both sides)"
        if r["pin"] == "no":
            line += f"  pinocchio: {r['pin_error']}"
        if r["wv"] == "no":
            line += f"  walkvision: {r['wv_error']}"
        print(line)
    n_files = len(files)
    free = [r for r in rows if r["root"] == "free"]
    pin_ok = sum(r["pin"] == "yes" for r in free)
    wv_ok = sum(r["wv"] == "yes" for r in free)
    both = [r for r in rows if "errors" in r]
    overall = max((max(r["errors"].values()) for r in both), default=0.0)
    per_col = {c: max((r["errors"][c] for r in both), default=0.0) for c in COLUMNS}
    print()
    print(f"{n_files} URDF files under {root}")
    print(f"Pinocchio loads {pin_ok}, walkvision loads {wv_ok}; compared {len(both)} "
          f"(file, root) pairs, {args.count} random states each, in {time.time() - t0:.0f} s")
    print("max abs error: " + ", ".join(f"{c} {e:.1e}" for c, e in per_col.items())
          + f"; overall {overall:.1e} (tolerance {args.tol:g})")
    if failures:
        print(f"\n{len(failures)} failure(s):")
        for f in failures:
            print(f"  {f}")
        return False
    print("all files Pinocchio loads load in walkvision and agree")
    return True


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="mode", required=True)
    e = sub.add_parser("eval")
    e.add_argument("urdf")
    e.add_argument("states")
    r = sub.add_parser("random")
    r.add_argument("urdf")
    r.add_argument("--count", type=int, default=10)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out")
    c = sub.add_parser("compare")
    c.add_argument("urdf")
    c.add_argument("--states")
    c.add_argument("--count", type=int, default=20)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--walkvision", default="target/release/walkvision")
    c.add_argument("--tol", type=float, default=1e-8)
    k = sub.add_parser("collection")
    k.add_argument("dir", nargs="?")
    k.add_argument("--walkvision", default="target/release/walkvision")
    k.add_argument("--count", type=int, default=5)
    k.add_argument("--seed", type=int, default=0)
    k.add_argument("--tol", type=float, default=1e-8)
    k.add_argument("--fixed-base-too", action="store_true")
    for p in (e, r, c):
        p.add_argument("--fixed-base", action="store_true")
    for p in (e, c):
        p.add_argument("--no-armature", action="store_true")
    args = ap.parse_args()

    if args.mode == "collection":
        sys.exit(0 if run_collection(args) else 1)
    if args.mode == "eval":
        with open(args.states) as f:
            states = json.load(f)
        out, _ = evaluate(args.urdf, states, args.fixed_base, not args.no_armature)
        print(json.dumps(out, indent=2))
    elif args.mode == "random":
        states = random_states(args.urdf, args.count, args.seed, args.fixed_base)
        text = json.dumps(states, indent=1)
        if args.out:
            with open(args.out, "w") as f:
                f.write(text + "\n")
        else:
            print(text)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            if args.states:
                spath = args.states
            else:
                spath = os.path.join(tmp, "states.json")
                with open(spath, "w") as f:
                    json.dump(random_states(args.urdf, args.count, args.seed, args.fixed_base), f)
            with open(spath) as f:
                states = json.load(f)
            cmd = [args.walkvision, "model", "eval", args.urdf, "--states", spath]
            if args.fixed_base:
                cmd.append("--fixed-base")
            if args.no_armature:
                cmd.append("--no-armature")
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                print(res.stderr, file=sys.stderr)
                raise SystemExit(f"{' '.join(cmd)} failed")
            ours = json.loads(res.stdout)
            theirs, conv = evaluate(args.urdf, states, args.fixed_base, not args.no_armature)
            print(f"{args.urdf}: {len(states)} states; base conversion check (Pinocchio "
                  f"classical acceleration vs input) max error {conv:.3e}")
            ok = compare(ours, theirs, args.tol)
            sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
