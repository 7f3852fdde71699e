//! `walkvision model ...`: inspect a URDF model and evaluate its kinematics and dynamics.
//!
//! - `walkvision model inspect FILE [--json]`: name, DOF, mass, CoM (neutral and, when a
//!   `half_sitting.toml` sits beside the URDF, at half-sitting, also relative to the sole
//!   plane when `r_sole`/`l_sole` frames exist), the joint table and the frames.
//! - `walkvision model eval FILE --states STATES.json`: for each state (base pose, world-frame
//!   base velocities and accelerations, joint q/v/a by name), the mass, CoM and its velocity,
//!   every link's pose, the inverse-dynamics joint torques (gravity 9.81 m/s^2 along -z) and
//!   the multi-body ZMP on `z = 0`, as JSON.
//!
//! The URDF's root gets a free-flyer unless `--fixed-base` is given. What the loader accepts
//! but questions (an inertia violating the triangle inequality, a revolute joint without
//! `<limit>`, a mimic joint, ...) is printed on standard error as `warning: ...` and listed
//! under `warnings` in `inspect`'s output; `--strict` refuses the file instead. An `armature.toml`
//! beside the URDF is applied (it enters the torques as `armature * a`) unless
//! `--no-armature` is given.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use model::posture::{Armature, Posture};
use model::urdf::{LoadOptions, LoadWarning, RootJoint};
use model::{Data, FrameKind, JointKind, Model};
use nalgebra::{DVector, Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize, Serializer};

/// Arguments of `walkvision model`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(clap::Subcommand, Debug)]
enum ModelCommand {
    /// Print a model's name, DOF, mass, CoM, joint table and frames.
    Inspect(InspectArgs),
    /// Evaluate kinematics and inverse dynamics for a list of states (JSON in, JSON out).
    Eval(EvalArgs),
}

/// Options shared by the subcommands.
#[derive(clap::Args, Debug)]
struct LoadArgs {
    /// The URDF file.
    file: PathBuf,
    /// Weld the root link to the world instead of giving it a free-flyer joint.
    #[arg(long)]
    fixed_base: bool,
    /// Ignore an `armature.toml` beside the URDF.
    #[arg(long)]
    no_armature: bool,
    /// Refuse the URDF on anything the loader would warn about.
    #[arg(long)]
    strict: bool,
}

#[derive(clap::Args, Debug)]
struct InspectArgs {
    #[command(flatten)]
    load: LoadArgs,
    /// Print a JSON document instead of tables.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Debug)]
struct EvalArgs {
    #[command(flatten)]
    load: LoadArgs,
    /// The states: a JSON list of {"base": {...}, "joints": {"NAME": {"q", "v", "a"}}}.
    #[arg(long)]
    states: PathBuf,
    /// Write the result here instead of standard output.
    #[arg(long, short)]
    output: Option<PathBuf>,
}

/// Run `walkvision model`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        ModelCommand::Inspect(a) => inspect(&a),
        ModelCommand::Eval(a) => eval(&a),
    }
}

/// The model of `args.file`, with the armature beside it unless disabled, and the loader's
/// warnings (also printed on standard error).
fn load_model(args: &LoadArgs) -> Result<(Model, Vec<LoadWarning>)> {
    let root = if args.fixed_base {
        RootJoint::Fixed
    } else {
        RootJoint::FreeFlyer
    };
    let options = LoadOptions::new(root).strict(args.strict);
    let (mut model, warnings) = Model::from_urdf_file_with_options(&args.file, &options)
        .with_context(|| format!("loading URDF {}", args.file.display()))?;
    for w in &warnings {
        eprintln!("warning: {}: {w}", args.file.display());
    }
    let arm = sidecar(&args.file, "armature.toml");
    if !args.no_armature && arm.is_file() {
        Armature::from_file(&arm)
            .and_then(|a| a.apply(&mut model))
            .with_context(|| format!("applying armature {}", arm.display()))?;
    }
    Ok((model, warnings))
}

fn sidecar(urdf: &Path, name: &str) -> PathBuf {
    urdf.parent().unwrap_or_else(|| Path::new(".")).join(name)
}

/// A map serialised in insertion order.
struct Ordered<T>(Vec<(String, T)>);

impl<T: Serialize> Serialize for Ordered<T> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

fn v3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// (w, x, y, z), sign chosen so that `w >= 0`.
fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.quaternion();
    let s = if c.w < 0.0 { -1.0 } else { 1.0 };
    [s * c.w, s * c.i, s * c.j, s * c.k]
}

// ----------------------------------------------------------------------------------------
// inspect
// ----------------------------------------------------------------------------------------

#[derive(Serialize)]
struct JointRow {
    index: usize,
    name: String,
    #[serde(rename = "type")]
    kind: &'static str,
    parent: String,
    body: String,
    axis: Option<[f64; 3]>,
    idx_q: usize,
    idx_v: usize,
    /// `null` when unbounded.
    lower: Option<f64>,
    upper: Option<f64>,
    velocity_limit: Option<f64>,
    effort_limit: Option<f64>,
    armature: f64,
}

#[derive(Serialize)]
struct FrameRow {
    index: usize,
    name: String,
    kind: &'static str,
    parent_joint: String,
    position: [f64; 3],
    quaternion: [f64; 4],
}

#[derive(Serialize)]
struct PostureReport {
    name: String,
    com: [f64; 3],
    /// CoM minus the midpoint of the `r_sole` and `l_sole` frames (world axes).
    com_from_sole_midpoint: Option<[f64; 3]>,
    /// Height of the sole plane (mean z of the two sole frames).
    sole_plane_z: Option<f64>,
}

#[derive(Serialize)]
struct WarningRow {
    element: String,
    message: String,
}

#[derive(Serialize)]
struct InspectReport {
    file: String,
    name: String,
    root: &'static str,
    nq: usize,
    nv: usize,
    actuated: usize,
    mass: f64,
    com_neutral: [f64; 3],
    posture: Option<PostureReport>,
    joints: Vec<JointRow>,
    frames: Vec<FrameRow>,
    geometries: usize,
    /// What the loader accepted but questions.
    warnings: Vec<WarningRow>,
}

fn finite_or_none(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn kind_name(k: &JointKind) -> &'static str {
    match k {
        JointKind::Universe => "universe",
        JointKind::FreeFlyer => "free_flyer",
        JointKind::Revolute { .. } => "revolute",
        JointKind::Prismatic { .. } => "prismatic",
    }
}

fn frame_kind_name(k: FrameKind) -> &'static str {
    match k {
        FrameKind::Body => "body",
        FrameKind::Joint => "joint",
        FrameKind::FixedJoint => "fixed_joint",
        FrameKind::Operational => "operational",
    }
}

fn posture_report(model: &Model, posture: &Posture) -> Result<PostureReport> {
    let q = posture.configuration(model)?;
    let mut data = Data::new(model);
    let com = model::center_of_mass(model, &mut data, &q);
    let soles = match (model.frame_id("r_sole"), model.frame_id("l_sole")) {
        (Some(r), Some(l)) => Some((
            model::frame_placement(model, &data, r).trans,
            model::frame_placement(model, &data, l).trans,
        )),
        _ => None,
    };
    Ok(PostureReport {
        name: posture.name.clone(),
        com: v3(&com),
        com_from_sole_midpoint: soles.map(|(r, l)| v3(&(com - (r + l) * 0.5))),
        sole_plane_z: soles.map(|(r, l)| 0.5 * (r.z + l.z)),
    })
}

fn inspect_report(args: &InspectArgs) -> Result<InspectReport> {
    let (model, warnings) = load_model(&args.load)?;
    let mut data = Data::new(&model);
    let q0 = model.neutral();
    let com0 = model::center_of_mass(&model, &mut data, &q0);
    let pfile = sidecar(&args.load.file, "half_sitting.toml");
    let posture = if pfile.is_file() {
        let p = Posture::from_file(&pfile)
            .with_context(|| format!("reading posture {}", pfile.display()))?;
        Some(
            posture_report(&model, &p)
                .with_context(|| format!("applying posture {}", pfile.display()))?,
        )
    } else {
        None
    };
    let joints = (1..model.njoints)
        .map(|j| {
            let (iq, iv) = (model.idx_q[j], model.idx_v[j]);
            let one_dof = matches!(
                model.kinds[j],
                JointKind::Revolute { .. } | JointKind::Prismatic { .. }
            );
            let axis = match model.kinds[j] {
                JointKind::Revolute { axis } | JointKind::Prismatic { axis } => Some(v3(&axis)),
                _ => None,
            };
            JointRow {
                index: j,
                name: model.names[j].clone(),
                kind: kind_name(&model.kinds[j]),
                parent: model.names[model.parents[j]].clone(),
                body: model.body_names[j].clone(),
                axis,
                idx_q: iq,
                idx_v: iv,
                lower: one_dof
                    .then(|| finite_or_none(model.lower_position_limit[iq]))
                    .flatten(),
                upper: one_dof
                    .then(|| finite_or_none(model.upper_position_limit[iq]))
                    .flatten(),
                velocity_limit: finite_or_none(model.velocity_limit[iv]),
                effort_limit: finite_or_none(model.effort_limit[iv]),
                armature: if one_dof { model.armature[iv] } else { 0.0 },
            }
        })
        .collect();
    let frames = model
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| FrameRow {
            index: k,
            name: f.name.clone(),
            kind: frame_kind_name(f.kind),
            parent_joint: model.names[f.parent_joint].clone(),
            position: v3(&f.placement.trans),
            quaternion: wxyz(&f.placement.quaternion()),
        })
        .collect();
    Ok(InspectReport {
        file: args.load.file.display().to_string(),
        name: model.name.clone(),
        root: if model.has_free_flyer() {
            "free_flyer"
        } else {
            "fixed"
        },
        nq: model.nq,
        nv: model.nv,
        actuated: model.actuated_joint_names().count(),
        mass: model.total_mass(),
        com_neutral: v3(&com0),
        posture,
        joints,
        frames,
        geometries: model.geometries.len(),
        warnings: warnings
            .into_iter()
            .map(|w| WarningRow {
                element: w.element,
                message: w.message,
            })
            .collect(),
    })
}

fn opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_string(), |v| format!("{v:.4}"))
}

fn fmt3(v: &[f64; 3]) -> String {
    format!("({:.4}, {:.4}, {:.4})", v[0], v[1], v[2])
}

fn inspect_text(r: &InspectReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "model      {} ({})", r.name, r.file);
    let _ = writeln!(s, "root       {}", r.root);
    let _ = writeln!(
        s,
        "dof        nq = {}, nv = {}, actuated joints = {}",
        r.nq, r.nv, r.actuated
    );
    let _ = writeln!(s, "mass       {:.6} kg", r.mass);
    let _ = writeln!(
        s,
        "CoM        {} m at the neutral configuration",
        fmt3(&r.com_neutral)
    );
    if let Some(p) = &r.posture {
        let _ = writeln!(s, "CoM        {} m at posture '{}'", fmt3(&p.com), p.name);
        if let (Some(c), Some(z)) = (&p.com_from_sole_midpoint, p.sole_plane_z) {
            let _ = writeln!(
                s,
                "           {} m from the sole midpoint (sole plane z = {:.6} m)",
                fmt3(c),
                z
            );
        }
    }
    let _ = writeln!(s, "geometries {}", r.geometries);
    let _ = writeln!(s, "warnings   {}", r.warnings.len());
    for w in &r.warnings {
        let _ = writeln!(s, "           {}: {}", w.element, w.message);
    }
    let _ = writeln!(s, "\njoints");
    let _ = writeln!(
        s,
        "{:>3}  {:<20} {:<10} {:<20} {:<18} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "#", "name", "type", "parent", "axis", "lower", "upper", "velocity", "effort", "armature"
    );
    for j in &r.joints {
        let axis = j.axis.map_or_else(
            || "-".to_string(),
            |a| format!("({:.3},{:.3},{:.3})", a[0], a[1], a[2]),
        );
        let _ = writeln!(
            s,
            "{:>3}  {:<20} {:<10} {:<20} {:<18} {:>9} {:>9} {:>9} {:>9} {:>10.6}",
            j.index,
            j.name,
            j.kind,
            j.parent,
            axis,
            opt(j.lower),
            opt(j.upper),
            opt(j.velocity_limit),
            opt(j.effort_limit),
            j.armature
        );
    }
    let _ = writeln!(s, "\nframes");
    let _ = writeln!(
        s,
        "{:>3}  {:<24} {:<12} {:<20} position in parent joint frame",
        "#", "name", "kind", "parent joint"
    );
    for f in &r.frames {
        let _ = writeln!(
            s,
            "{:>3}  {:<24} {:<12} {:<20} {}",
            f.index,
            f.name,
            f.kind,
            f.parent_joint,
            fmt3(&f.position)
        );
    }
    s
}

fn inspect(args: &InspectArgs) -> Result<()> {
    let r = inspect_report(args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{}", inspect_text(&r));
    }
    Ok(())
}

// ----------------------------------------------------------------------------------------
// eval
// ----------------------------------------------------------------------------------------

/// Base state of the root link's origin, world frame.
#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
struct BaseIn {
    #[serde(default)]
    position: Option<[f64; 3]>,
    /// (w, x, y, z).
    #[serde(default)]
    quaternion: Option<[f64; 4]>,
    #[serde(default)]
    linear_velocity: Option<[f64; 3]>,
    #[serde(default)]
    angular_velocity: Option<[f64; 3]>,
    /// d/dt of the world-frame linear velocity of the root origin.
    #[serde(default)]
    linear_acceleration: Option<[f64; 3]>,
    /// d/dt of the world-frame angular velocity.
    #[serde(default)]
    angular_acceleration: Option<[f64; 3]>,
}

#[derive(Deserialize, Debug, Default, Clone, Copy)]
#[serde(deny_unknown_fields)]
struct JointIn {
    #[serde(default)]
    q: f64,
    #[serde(default)]
    v: f64,
    #[serde(default)]
    a: f64,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct StateIn {
    #[serde(default)]
    base: Option<BaseIn>,
    #[serde(default)]
    joints: BTreeMap<String, JointIn>,
}

#[derive(Serialize)]
struct LinkPose {
    position: [f64; 3],
    quaternion: [f64; 4],
}

#[derive(Serialize)]
struct StateOut {
    mass: f64,
    com: [f64; 3],
    com_velocity: [f64; 3],
    links: Ordered<LinkPose>,
    joint_torques: Ordered<f64>,
    /// `null` when the vertical reaction is not positive (no ZMP).
    zmp: Option<[f64; 2]>,
    /// The wrench `[f; n]` the environment applies at the root (world frame, moment about
    /// the world origin): for a free-flyer the contact wrench, for a fixed base the mount's
    /// reaction (including the weight of the links welded to it).
    base_wrench: [f64; 6],
    /// The joint-space inertia matrix (CRBA, armature included), rows and columns by
    /// velocity coordinate name (see [`velocity_names`]).
    mass_matrix: Ordered<Ordered<f64>>,
    /// Forward dynamics (ABA) with zero joint torques and no external force: the
    /// acceleration of every velocity coordinate (the free-flyer's as the derivative of its
    /// local velocity). `null` when the mass matrix is singular (no Cholesky factor).
    passive_acceleration: Option<Ordered<f64>>,
}

/// A name per velocity coordinate: the joint name, or `root_joint.vx` ... `root_joint.wz`
/// for the free-flyer's six.
fn velocity_names(model: &Model) -> Vec<String> {
    let mut names = vec![String::new(); model.nv];
    for j in 1..model.njoints {
        let iv = model.idx_v[j];
        match model.kinds[j] {
            JointKind::FreeFlyer => {
                for (k, c) in ["vx", "vy", "vz", "wx", "wy", "wz"].iter().enumerate() {
                    names[iv + k] = format!("{}.{c}", model.names[j]);
                }
            }
            JointKind::Universe => {}
            _ => names[iv] = model.names[j].clone(),
        }
    }
    names
}

fn check_finite(state: usize, what: &str, vals: &[f64]) -> Result<()> {
    if vals.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        bail!("state {state}: {what} is not finite: {vals:?}")
    }
}

/// The configuration, velocity and acceleration of state `k`.
#[derive(Debug)]
struct Motion3 {
    q: DVector<f64>,
    v: DVector<f64>,
    a: DVector<f64>,
}

fn state_to_qva(model: &Model, k: usize, s: &StateIn) -> Result<Motion3> {
    let mut q = model.neutral();
    let mut v = DVector::zeros(model.nv);
    let mut a = DVector::zeros(model.nv);
    for (name, j) in &s.joints {
        check_finite(k, &format!("joint '{name}'"), &[j.q, j.v, j.a])?;
        let id = model
            .joint_id(name)
            .filter(|&id| {
                matches!(
                    model.kinds[id],
                    JointKind::Revolute { .. } | JointKind::Prismatic { .. }
                )
            })
            .with_context(|| format!("state {k}: unknown joint '{name}'"))?;
        q[model.idx_q[id]] = j.q;
        v[model.idx_v[id]] = j.v;
        a[model.idx_v[id]] = j.a;
    }
    match (&s.base, model.has_free_flyer()) {
        (Some(_), false) => bail!(
            "state {k}: 'base' given but the model has a fixed base (omit 'base', or drop --fixed-base)"
        ),
        (None, _) => {}
        (Some(b), true) => {
            let z3 = [0.0; 3];
            let p = b.position.unwrap_or(z3);
            let quat = b.quaternion.unwrap_or([1.0, 0.0, 0.0, 0.0]);
            let (vw, ww) = (
                b.linear_velocity.unwrap_or(z3),
                b.angular_velocity.unwrap_or(z3),
            );
            let (aw, alw) = (
                b.linear_acceleration.unwrap_or(z3),
                b.angular_acceleration.unwrap_or(z3),
            );
            for (what, x) in [
                ("base position", &p[..]),
                ("base quaternion", &quat[..]),
                ("base linear_velocity", &vw[..]),
                ("base angular_velocity", &ww[..]),
                ("base linear_acceleration", &aw[..]),
                ("base angular_acceleration", &alw[..]),
            ] {
                check_finite(k, what, x)?;
            }
            let raw = Quaternion::new(quat[0], quat[1], quat[2], quat[3]);
            if (raw.norm() - 1.0).abs() > 1e-6 {
                bail!(
                    "state {k}: base quaternion {quat:?} (w, x, y, z) is not of unit norm ({})",
                    raw.norm()
                );
            }
            let r = UnitQuaternion::from_quaternion(raw);
            let rot = r.to_rotation_matrix();
            let (vw, ww, aw, alw) = (
                Vector3::from(vw),
                Vector3::from(ww),
                Vector3::from(aw),
                Vector3::from(alw),
            );
            // World-frame velocities of the root origin -> local spatial velocity, and their
            // time derivatives -> local spatial acceleration:
            // v = R^T v_w, w = R^T w_w; dv/dt = R^T (a_w - w_w x v_w), dw/dt = R^T alpha_w.
            let v_loc = rot.inverse() * vw;
            let w_loc = rot.inverse() * ww;
            let a_loc = rot.inverse() * (aw - ww.cross(&vw));
            let al_loc = rot.inverse() * alw;
            let (iq, iv) = (model.idx_q[1], model.idx_v[1]);
            let c = r.quaternion();
            for (i, x) in [p[0], p[1], p[2], c.w, c.i, c.j, c.k]
                .into_iter()
                .enumerate()
            {
                q[iq + i] = x;
            }
            for i in 0..3 {
                v[iv + i] = v_loc[i];
                v[iv + 3 + i] = w_loc[i];
                a[iv + i] = a_loc[i];
                a[iv + 3 + i] = al_loc[i];
            }
        }
    }
    Ok(Motion3 { q, v, a })
}

/// Evaluate one state.
fn eval_state(model: &Model, data: &mut Data, m: &Motion3) -> StateOut {
    model::center_of_mass_v(model, data, &m.q, &m.v);
    let com = data.com;
    let vcom = data.vcom;
    model::forward_kinematics(model, data, &m.q);
    let links = model
        .frames
        .iter()
        .enumerate()
        .filter(|(_, f)| {
            f.kind == FrameKind::Body && !(f.parent_joint == 0 && f.name == "universe")
        })
        .map(|(k, f)| {
            let p = model::frame_placement(model, data, k);
            (
                f.name.clone(),
                LinkPose {
                    position: v3(&p.trans),
                    quaternion: wxyz(&p.quaternion()),
                },
            )
        })
        .collect();
    model::rnea(model, data, &m.q, &m.v, &m.a);
    let joint_torques = (1..model.njoints)
        .filter(|&j| {
            matches!(
                model.kinds[j],
                JointKind::Revolute { .. } | JointKind::Prismatic { .. }
            )
        })
        .map(|j| (model.names[j].clone(), data.tau[model.idx_v[j]]))
        .collect();
    // Reaction at the root: the wrench flowing into the universe from the moving bodies
    // (data.f[0] after the RNEA), plus the weight of the links welded to the universe.
    let mut w = data.f[0];
    let i0 = &model.inertias[0];
    if i0.mass > 0.0 {
        w += i0.mul_motion(&model::Motion::new(-model.gravity, Vector3::zeros()));
    }
    let zmp = model::zmp_of_wrench(&w, 0.0).map(|p| [p.x, p.y]);
    let wv = w.to_vector();
    let names = velocity_names(model);
    let mm = model::crba(model, data, &m.q).clone();
    let mass_matrix = Ordered(
        names
            .iter()
            .enumerate()
            .map(|(r, rn)| {
                let row = names
                    .iter()
                    .enumerate()
                    .map(|(c, cn)| (cn.clone(), mm[(r, c)]))
                    .collect();
                (rn.clone(), Ordered(row))
            })
            .collect(),
    );
    let passive_acceleration = mm.cholesky().map(|_| {
        let tau = DVector::zeros(model.nv);
        let ddq = model::aba(model, data, &m.q, &m.v, &tau, None);
        Ordered(
            names
                .iter()
                .enumerate()
                .map(|(k, n)| (n.clone(), ddq[k]))
                .collect(),
        )
    });
    StateOut {
        mass: model.total_mass(),
        com: v3(&com),
        com_velocity: v3(&vcom),
        links: Ordered(links),
        joint_torques: Ordered(joint_torques),
        zmp,
        base_wrench: [wv[0], wv[1], wv[2], wv[3], wv[4], wv[5]],
        mass_matrix,
        passive_acceleration,
    }
}

fn eval(args: &EvalArgs) -> Result<()> {
    let (model, _) = load_model(&args.load)?;
    let text = std::fs::read_to_string(&args.states)
        .with_context(|| format!("reading states {}", args.states.display()))?;
    let states: Vec<StateIn> = serde_json::from_str(&text)
        .with_context(|| format!("parsing states {}", args.states.display()))?;
    let mut data = Data::new(&model);
    let mut out = Vec::with_capacity(states.len());
    for (k, s) in states.iter().enumerate() {
        let m = state_to_qva(&model, k, s)
            .with_context(|| format!("in states {}", args.states.display()))?;
        out.push(eval_state(&model, &mut data, &m));
    }
    let json = serde_json::to_string_pretty(&out)?;
    match &args.output {
        Some(p) => {
            std::fs::write(p, json + "\n").with_context(|| format!("writing {}", p.display()))?
        }
        None => println!("{json}"),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const URDF: &str = r#"<robot name="t">
      <link name="base"><inertial><mass value="3"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
      <link name="arm"><inertial><origin xyz="0 0 -0.2"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
      <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
        <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
    </robot>"#;

    fn state(json: &str) -> StateIn {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn base_conversion_world_to_local() {
        let m = Model::from_urdf_str(URDF, RootJoint::FreeFlyer).unwrap();
        // 90 degrees about z: world x is local -y.
        let s = state(
            r#"{"base": {"position": [1, 2, 3], "quaternion": [0.7071067811865476, 0, 0, 0.7071067811865476],
                "linear_velocity": [1, 0, 0], "angular_velocity": [0, 0, 2],
                "linear_acceleration": [0, 0, 0], "angular_acceleration": [0, 0, 0]},
                "joints": {"j": {"q": 0.5, "v": 0.1}}}"#,
        );
        let x = state_to_qva(&m, 0, &s).unwrap();
        assert!((x.q[7] - 0.5).abs() < 1e-15 && (x.v[6] - 0.1).abs() < 1e-15);
        assert!((x.v[0] - 0.0).abs() < 1e-12 && (x.v[1] + 1.0).abs() < 1e-12);
        assert!((x.v[5] - 2.0).abs() < 1e-12);
        // Uniform circular motion of the origin would need a_w = w x v; here a_w = 0, so the
        // body-frame derivative is -R^T (w x v) = -R^T (0, 2, 0) = (-2, 0, 0) in local axes.
        assert!(
            (x.a[0] + 2.0).abs() < 1e-12 && x.a[1].abs() < 1e-12,
            "{}",
            x.a
        );
    }

    #[test]
    fn static_state_zmp_is_below_the_com_and_torques_hold_gravity() {
        let m = Model::from_urdf_str(URDF, RootJoint::FreeFlyer).unwrap();
        let mut data = Data::new(&m);
        let s = state(r#"{"base": {"position": [0.3, -0.2, 1.0]}, "joints": {"j": {"q": 0.4}}}"#);
        let x = state_to_qva(&m, 0, &s).unwrap();
        let out = eval_state(&m, &mut data, &x);
        let zmp = out.zmp.unwrap();
        assert!((zmp[0] - out.com[0]).abs() < 1e-12 && (zmp[1] - out.com[1]).abs() < 1e-12);
        // Arm CoM at 0.2 m below the pivot, rotated by 0.4 rad about y: tau = m g l sin(q).
        let tau = out.joint_torques.0[0].1;
        assert!(
            (tau - 1.0 * 9.81 * 0.2 * 0.4f64.sin()).abs() < 1e-12,
            "{tau}"
        );
        assert!((out.base_wrench[2] - 4.0 * 9.81).abs() < 1e-12);
        assert_eq!(out.links.0.len(), 2);
    }

    #[test]
    fn bad_states_are_rejected() {
        let m = Model::from_urdf_str(URDF, RootJoint::FreeFlyer).unwrap();
        let e = state_to_qva(&m, 3, &state(r#"{"joints": {"nope": {"q": 1}}}"#)).unwrap_err();
        assert!(format!("{e:#}").contains("unknown joint 'nope'"), "{e:#}");
        let e =
            state_to_qva(&m, 0, &state(r#"{"base": {"quaternion": [1, 1, 0, 0]}}"#)).unwrap_err();
        assert!(format!("{e:#}").contains("unit norm"), "{e:#}");
        assert!(serde_json::from_str::<StateIn>(r#"{"base": {"pos": [0, 0, 0]}}"#).is_err());
        let fixed = Model::from_urdf_str(URDF, RootJoint::Fixed).unwrap();
        assert!(state_to_qva(&fixed, 0, &state(r#"{"base": {}}"#)).is_err());
        assert!(state_to_qva(&fixed, 0, &state(r#"{"joints": {"j": {"q": 1}}}"#)).is_ok());
    }

    #[test]
    fn fixed_base_reaction_includes_the_welded_root() {
        let m = Model::from_urdf_str(URDF, RootJoint::Fixed).unwrap();
        let mut data = Data::new(&m);
        let x = state_to_qva(&m, 0, &state(r#"{"joints": {"j": {"q": 0.0}}}"#)).unwrap();
        let out = eval_state(&m, &mut data, &x);
        assert!((out.base_wrench[2] - 4.0 * 9.81).abs() < 1e-12);
        assert!((out.mass - 4.0).abs() < 1e-12);
    }
}
