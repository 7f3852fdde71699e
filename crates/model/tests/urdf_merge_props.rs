//! Property test of URDF loading: for random trees of links joined by fixed, revolute,
//! continuous and prismatic joints (random origins, axes, inertial origins and inertias,
//! some massless links), the loaded model, whose fixed joints are merged, has the same total
//! mass, centre of mass, composite rotational inertia and link placements as the URDF
//! evaluated link by link, at random configurations.

use std::collections::HashMap;
use std::fmt::Write as _;

use model::urdf::RootJoint;
use model::{JointKind, Model, Se3};
use nalgebra::{DVector, Matrix3, Rotation3, Unit, Vector3};
use proptest::prelude::*;
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Fixed,
    Revolute,
    Continuous,
    Prismatic,
}

struct LinkSpec {
    name: String,
    mass: f64,
    com: Se3,
    /// Tensor about the CoM in the inertial frame.
    tensor: Matrix3<f64>,
}

struct JointSpec {
    name: String,
    kind: Kind,
    parent: usize,
    child: usize,
    origin: ([f64; 3], [f64; 3]),
    axis: Vector3<f64>,
}

fn rand3(rng: &mut SmallRng, r: f64) -> [f64; 3] {
    [
        rng.random_range(-r..r),
        rng.random_range(-r..r),
        rng.random_range(-r..r),
    ]
}

fn random_robot(seed: u64) -> (Vec<LinkSpec>, Vec<JointSpec>, String) {
    let mut rng = SmallRng::seed_from_u64(seed);
    let n = rng.random_range(2..9);
    let mut links = Vec::new();
    for k in 0..n {
        let massless = rng.random_bool(0.2);
        let mass = if massless {
            0.0
        } else {
            rng.random_range(0.1..5.0)
        };
        // A box of random sides: its tensor always satisfies the triangle inequality.
        let (x, y, z) = (
            rng.random_range(0.05..0.5),
            rng.random_range(0.05..0.5),
            rng.random_range(0.05..0.5),
        );
        let tensor = Matrix3::from_diagonal(&Vector3::new(
            mass / 12.0 * (y * y + z * z),
            mass / 12.0 * (x * x + z * z),
            mass / 12.0 * (x * x + y * y),
        ));
        let (xyz, rpy) = (rand3(&mut rng, 0.3), rand3(&mut rng, 3.0));
        links.push(LinkSpec {
            name: format!("link{k}"),
            mass,
            com: Se3::from_rpy_xyz(rpy, xyz),
            tensor,
        });
    }
    let mut joints = Vec::new();
    for k in 1..n {
        let kind = match rng.random_range(0..4) {
            0 => Kind::Fixed,
            1 => Kind::Revolute,
            2 => Kind::Continuous,
            _ => Kind::Prismatic,
        };
        let axis = loop {
            let a = Vector3::from(rand3(&mut rng, 1.0));
            if a.norm() > 0.1 {
                break a;
            }
        };
        joints.push(JointSpec {
            name: format!("joint{k}"),
            kind,
            parent: rng.random_range(0..k),
            child: k,
            origin: (rand3(&mut rng, 0.5), rand3(&mut rng, 3.0)),
            axis,
        });
    }
    // File order: shuffled links and joints.
    let mut link_order: Vec<usize> = (0..n).collect();
    link_order.shuffle(&mut rng);
    let mut joint_order: Vec<usize> = (0..joints.len()).collect();
    joint_order.shuffle(&mut rng);
    let mut xml = String::from("<robot name=\"random\">\n");
    for &k in &link_order {
        let l = &links[k];
        let rpy = Rotation3::from_matrix_unchecked(l.com.rot).euler_angles();
        let t = &l.tensor;
        let _ = writeln!(
            xml,
            r#"<link name="{}"><inertial><origin xyz="{:e} {:e} {:e}" rpy="{:e} {:e} {:e}"/><mass value="{:e}"/><inertia ixx="{:e}" ixy="0" ixz="0" iyy="{:e}" iyz="0" izz="{:e}"/></inertial></link>"#,
            l.name,
            l.com.trans.x,
            l.com.trans.y,
            l.com.trans.z,
            rpy.0,
            rpy.1,
            rpy.2,
            l.mass,
            t[(0, 0)],
            t[(1, 1)],
            t[(2, 2)]
        );
    }
    for &k in &joint_order {
        let j = &joints[k];
        let t = match j.kind {
            Kind::Fixed => "fixed",
            Kind::Revolute => "revolute",
            Kind::Continuous => "continuous",
            Kind::Prismatic => "prismatic",
        };
        let limit = match j.kind {
            Kind::Revolute => r#"<limit lower="-3" upper="3" effort="10" velocity="5"/>"#,
            Kind::Prismatic => r#"<limit lower="-1" upper="1" effort="10" velocity="5"/>"#,
            _ => "",
        };
        let (xyz, rpy) = j.origin;
        let _ = writeln!(
            xml,
            r#"<joint name="{}" type="{t}"><origin xyz="{:e} {:e} {:e}" rpy="{:e} {:e} {:e}"/><parent link="{}"/><child link="{}"/><axis xyz="{:e} {:e} {:e}"/>{limit}</joint>"#,
            j.name,
            xyz[0],
            xyz[1],
            xyz[2],
            rpy[0],
            rpy[1],
            rpy[2],
            links[j.parent].name,
            links[j.child].name,
            j.axis.x,
            j.axis.y,
            j.axis.z
        );
    }
    xml.push_str("</robot>\n");
    (links, joints, xml)
}

/// World placement of every link, evaluated joint by joint on the URDF description.
fn urdf_link_placements(
    links: &[LinkSpec],
    joints: &[JointSpec],
    base: &Se3,
    q: &HashMap<String, f64>,
) -> Vec<Se3> {
    let mut out = vec![Se3::identity(); links.len()];
    out[0] = *base;
    // Children always have a larger index than their parent (see random_robot).
    for j in joints {
        let origin = Se3::from_rpy_xyz(j.origin.1, j.origin.0);
        let x = q.get(&j.name).copied().unwrap_or(0.0);
        let axis = j.axis.normalize();
        let motion = match j.kind {
            Kind::Fixed => Se3::identity(),
            Kind::Revolute | Kind::Continuous => Se3::new(
                *Rotation3::from_axis_angle(&Unit::new_normalize(axis), x).matrix(),
                Vector3::zeros(),
            ),
            Kind::Prismatic => Se3::new(Matrix3::identity(), axis * x),
        };
        out[j.child] = out[j.parent].mul(&origin).mul(&motion);
    }
    out
}

/// World placements of the model's joint frames, by this file's own forward kinematics.
fn model_fk(m: &Model, q: &DVector<f64>) -> Vec<Se3> {
    let mut o = vec![Se3::identity(); m.njoints];
    for j in 1..m.njoints {
        let iq = m.idx_q[j];
        let motion = match m.kinds[j] {
            JointKind::FreeFlyer => model::free_flyer_placement(q, iq),
            JointKind::Revolute { axis } => Se3::new(
                *Rotation3::from_axis_angle(&Unit::new_normalize(axis), q[iq]).matrix(),
                Vector3::zeros(),
            ),
            JointKind::Prismatic { axis } => Se3::new(Matrix3::identity(), axis * q[iq]),
            JointKind::Universe => Se3::identity(),
        };
        o[j] = o[m.parents[j]].mul(&m.placements[j]).mul(&motion);
    }
    o
}

fn parallel_axis(mass: f64, d: Vector3<f64>) -> Matrix3<f64> {
    mass * (Matrix3::identity() * d.dot(&d) - d * d.transpose())
}

fn check(seed: u64, root: RootJoint) -> Result<(), TestCaseError> {
    let (links, joints, xml) = random_robot(seed);
    let m = Model::from_urdf_str(&xml, root).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let movable = joints.iter().filter(|j| j.kind != Kind::Fixed).count();
    prop_assert_eq!(m.actuated_joint_names().count(), movable);
    let mut rng = SmallRng::seed_from_u64(seed ^ 0x5eed);
    let mut q = m.neutral();
    let mut qmap = HashMap::new();
    for j in joints.iter().filter(|j| j.kind != Kind::Fixed) {
        let x = rng.random_range(-1.0..1.0);
        let id = m.joint_id(&j.name).expect("movable joint in the model");
        q[m.idx_q[id]] = x;
        qmap.insert(j.name.clone(), x);
    }
    let mut base = Se3::identity();
    if root == RootJoint::FreeFlyer {
        let r = nalgebra::UnitQuaternion::from_scaled_axis(Vector3::from(rand3(&mut rng, 2.0)));
        base = Se3::from_quat(&r, Vector3::from(rand3(&mut rng, 1.0)));
        let c = r.quaternion();
        for (k, x) in [base.trans.x, base.trans.y, base.trans.z, c.w, c.i, c.j, c.k]
            .into_iter()
            .enumerate()
        {
            q[k] = x;
        }
    }
    let places = urdf_link_placements(&links, &joints, &base, &qmap);
    let o = model_fk(&m, &q);
    // Link placements through the model's body frames.
    for (l, p) in links.iter().zip(&places) {
        let f = &m.frames[m.frame_id(&l.name).expect("link frame")];
        let w = o[f.parent_joint].mul(&f.placement);
        prop_assert!((w.trans - p.trans).norm() < 1e-9, "{} position", l.name);
        prop_assert!((w.rot - p.rot).norm() < 1e-9, "{} rotation", l.name);
    }
    // Mass, CoM and composite inertia about the CoM.
    let mass: f64 = links.iter().map(|l| l.mass).sum();
    prop_assert!((m.total_mass() - mass).abs() < 1e-9);
    if mass <= 0.0 {
        return Ok(());
    }
    let com = links
        .iter()
        .zip(&places)
        .map(|(l, p)| l.mass * p.act_point(&l.com.trans))
        .sum::<Vector3<f64>>()
        / mass;
    let com_model = m
        .inertias
        .iter()
        .zip(&o)
        .map(|(i, oj)| i.mass * oj.act_point(&i.lever))
        .sum::<Vector3<f64>>()
        / mass;
    prop_assert!((com - com_model).norm() < 1e-9, "{} vs {}", com, com_model);
    let mut i_urdf = Matrix3::zeros();
    for (l, p) in links.iter().zip(&places) {
        let w = p.mul(&l.com);
        i_urdf += w.rot * l.tensor * w.rot.transpose() + parallel_axis(l.mass, w.trans - com);
    }
    let mut i_model = Matrix3::zeros();
    for (i, oj) in m.inertias.iter().zip(&o) {
        i_model += oj.rot * i.inertia_com * oj.rot.transpose()
            + parallel_axis(i.mass, oj.act_point(&i.lever) - com);
    }
    prop_assert!(
        (i_urdf - i_model).norm() < 1e-9,
        "{} vs {}",
        i_urdf,
        i_model
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn merged_model_matches_urdf_free_flyer(seed in any::<u64>()) {
        check(seed, RootJoint::FreeFlyer)?;
    }

    #[test]
    fn merged_model_matches_urdf_fixed_base(seed in any::<u64>()) {
        check(seed, RootJoint::Fixed)?;
    }
}
