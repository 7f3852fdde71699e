//! The `trajectory.csv` format shared by `walk`, `step-over` and the simulator outputs:
//! one row per control tick, `t, base_x, base_y, base_z, base_qw, base_qx, base_qy, base_qz,`
//! then one column per actuated joint named as in the URDF, then `com_x, com_y, com_z,
//! zmp_ref_x, zmp_ref_y, zmp_x, zmp_y, support`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use model::Model;
use nalgebra::DVector;

/// One row: `q` is the full configuration (base pose with the quaternion (w, x, y, z), then
/// the joints, as in the model's configuration vector).
pub struct Row<'a> {
    /// Time (s).
    pub t: f64,
    /// Configuration.
    pub q: &'a DVector<f64>,
    /// CoM (m, world).
    pub com: [f64; 3],
    /// ZMP reference (m).
    pub zmp_ref: [f64; 2],
    /// Multi-body ZMP of the motion (m).
    pub zmp: [f64; 2],
    /// `left`, `right` or `double`.
    pub support: &'a str,
}

/// Write the rows to `path`.
pub fn write<'a>(
    path: &Path,
    model: &Model,
    rows: impl ExactSizeIterator<Item = Row<'a>>,
) -> Result<()> {
    let mut out = String::with_capacity(rows.len() * 600);
    out.push_str("t,base_x,base_y,base_z,base_qw,base_qx,base_qy,base_qz");
    for n in model.actuated_joint_names() {
        out.push(',');
        out.push_str(n);
    }
    out.push_str(",com_x,com_y,com_z,zmp_ref_x,zmp_ref_y,zmp_x,zmp_y,support\n");
    for r in rows {
        write!(out, "{:.3}", r.t)?;
        for v in r.q.iter() {
            write!(out, ",{v:.9}")?;
        }
        writeln!(
            out,
            ",{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{}",
            r.com[0], r.com[1], r.com[2], r.zmp_ref[0], r.zmp_ref[1], r.zmp[0], r.zmp[1], r.support
        )?;
    }
    std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))
}
