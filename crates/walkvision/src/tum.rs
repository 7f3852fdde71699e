//! The TUM RGB-D dataset layout (Sturm et al. 2012), read and written as the benchmark's own
//! tools (`associate.py`, `evaluate_ate.py`) and `evo` do:
//!
//! - `rgb.txt`: one frame per line, `timestamp path` (the path relative to the dataset
//!   folder, e.g. `rgb/1305031102.175304.png`); lines starting with `#` and blank lines are
//!   comments;
//! - pose files (`groundtruth.txt`, and here `odometry.txt` and the estimated
//!   `trajectory.txt`): `timestamp tx ty tz qx qy qz qw`, the pose of the camera's optical
//!   frame (z forward, x right, y down) in the world, metres; **the quaternion is written
//!   `(x, y, z, w)`**, the TUM order, unlike the `(w, x, y, z)` of the rest of walkvision
//!   (converted here, at the edge).
//!
//! Timestamps are seconds (any origin). The frames of different files are associated by
//! nearest timestamp within a tolerance (`associate.py`'s `--max_difference`, 0.02 s by
//! default), so recordings whose ground truth runs at another rate than the camera load
//! unchanged.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use nalgebra::{UnitQuaternion, Vector3};

/// Units per metre of the 16-bit depth PNGs (`depth.txt`), the TUM RGB-D convention.
pub const DEPTH_SCALE: f64 = 5000.0;

/// One frame of `rgb.txt` (or `depth.txt`).
#[derive(Clone, Debug, PartialEq)]
pub struct FrameEntry {
    /// Timestamp, s.
    pub time: f64,
    /// The image path as written in the file (relative to the dataset folder).
    pub path: PathBuf,
    /// Line number in the file (1-based), for error messages.
    pub line: usize,
}

/// A timed pose of the camera's optical frame in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedPose {
    /// Timestamp, s.
    pub time: f64,
    /// Position, metres.
    pub position: Vector3<f64>,
    /// Orientation (optical frame to world).
    pub rotation: UnitQuaternion<f64>,
}

/// Content lines of a TUM text file: `(line number, trimmed text)`, comments and blank
/// lines skipped.
fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

fn parse_time(s: &str, name: &str, line: usize) -> Result<f64> {
    match s.parse::<f64>() {
        Ok(t) if t.is_finite() => Ok(t),
        _ => bail!("{name} line {line}: '{s}' is not a timestamp"),
    }
}

fn check_order(prev: Option<f64>, t: f64, name: &str, line: usize) -> Result<()> {
    if let Some(p) = prev
        && t <= p
    {
        bail!(
            "{name} line {line}: timestamp {t} is not after the previous one ({p}); the \
             timestamps must increase"
        );
    }
    Ok(())
}

/// Parse `rgb.txt` (`name` is used in messages). Timestamps must increase strictly.
///
/// # Errors
/// A malformed line, a decreasing or repeated timestamp, or no frame at all, naming the line.
pub fn parse_frames(text: &str, name: &str) -> Result<Vec<FrameEntry>> {
    let mut out: Vec<FrameEntry> = Vec::new();
    for (line, l) in content_lines(text) {
        let mut it = l.split_whitespace();
        let (Some(t), Some(p), None) = (it.next(), it.next(), it.next()) else {
            bail!("{name} line {line}: expected 'timestamp path', got '{l}'");
        };
        let time = parse_time(t, name, line)?;
        check_order(out.last().map(|f| f.time), time, name, line)?;
        out.push(FrameEntry {
            time,
            path: PathBuf::from(p),
            line,
        });
    }
    if out.is_empty() {
        bail!("{name} lists no frame");
    }
    Ok(out)
}

/// Parse a TUM pose file (`timestamp tx ty tz qx qy qz qw`). Timestamps must increase
/// strictly; quaternions are normalised (a zero or non-finite one is an error).
///
/// # Errors
/// A malformed line, a bad quaternion, a decreasing or repeated timestamp, naming the line.
pub fn parse_poses(text: &str, name: &str) -> Result<Vec<TimedPose>> {
    let mut out: Vec<TimedPose> = Vec::new();
    for (line, l) in content_lines(text) {
        let fields: Vec<&str> = l.split_whitespace().collect();
        if fields.len() != 8 {
            bail!(
                "{name} line {line}: expected 8 fields 'timestamp tx ty tz qx qy qz qw', got {}",
                fields.len()
            );
        }
        let time = parse_time(fields[0], name, line)?;
        let mut v = [0.0; 7];
        for (k, f) in fields[1..].iter().enumerate() {
            v[k] = match f.parse::<f64>() {
                Ok(x) if x.is_finite() => x,
                _ => bail!("{name} line {line}: field {} '{f}' is not a number", k + 2),
            };
        }
        let q = nalgebra::Quaternion::new(v[6], v[3], v[4], v[5]);
        let n = q.norm();
        if n.is_nan() || n <= 1e-9 {
            bail!("{name} line {line}: the quaternion (qx qy qz qw) is zero");
        }
        check_order(out.last().map(|p| p.time), time, name, line)?;
        out.push(TimedPose {
            time,
            position: Vector3::new(v[0], v[1], v[2]),
            rotation: UnitQuaternion::from_quaternion(q),
        });
    }
    Ok(out)
}

/// The index of the pose nearest to `t` in `poses` (sorted by time) when it is within
/// `tolerance` seconds.
pub fn nearest(poses: &[TimedPose], t: f64, tolerance: f64) -> Option<usize> {
    let i = poses.partition_point(|p| p.time < t);
    let mut best: Option<(f64, usize)> = None;
    for j in [i.wrapping_sub(1), i] {
        if let Some(p) = poses.get(j) {
            let d = (p.time - t).abs();
            if d <= tolerance && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, j));
            }
        }
    }
    best.map(|(_, j)| j)
}

/// One line of a TUM pose file (6 decimals on the time, 9 on the pose).
pub fn pose_line(out: &mut String, p: &TimedPose) {
    let q = p.rotation.quaternion();
    let _ = writeln!(
        out,
        "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
        p.time, p.position.x, p.position.y, p.position.z, q.i, q.j, q.k, q.w
    );
}

/// A whole TUM pose file with a comment header.
pub fn poses_text(header: &str, poses: &[TimedPose]) -> String {
    let mut s = String::new();
    for l in header.lines() {
        let _ = writeln!(s, "# {l}");
    }
    s.push_str("# timestamp tx ty tz qx qy qz qw\n");
    for p in poses {
        pose_line(&mut s, p);
    }
    s
}

/// The image of `frame` in the dataset folder `dir`.
pub fn image_path(dir: &Path, frame: &FrameEntry) -> PathBuf {
    dir.join(&frame.path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_tum_layout_with_comments() {
        let rgb = "# color images\n# file: 'x.bag'\n# timestamp filename\n\
                   1305031102.175304 rgb/1305031102.175304.png\n\
                   1305031102.211214 rgb/1305031102.211214.png\n";
        let f = parse_frames(rgb, "rgb.txt").expect("frames");
        assert_eq!(f.len(), 2);
        assert_eq!(f[1].path, PathBuf::from("rgb/1305031102.211214.png"));
        assert_eq!(f[1].line, 5);
        let gt =
            "# ground truth\n1305031102.1758 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248\n";
        let p = parse_poses(gt, "groundtruth.txt").expect("poses");
        assert!((p[0].rotation.quaternion().norm() - 1.0).abs() < 1e-12);
        assert!(p[0].rotation.quaternion().w < 0.0 && p[0].rotation.quaternion().i > 0.0);
        let mut s = String::new();
        pose_line(&mut s, &p[0]);
        let back = parse_poses(&s, "x").expect("round trip");
        assert!((back[0].position - p[0].position).norm() < 1e-9);
        assert!(back[0].rotation.angle_to(&p[0].rotation) < 1e-8);
    }

    #[test]
    fn rejects_bad_lines_and_order() {
        let e = parse_frames("1.0 a.png\n0.5 b.png\n", "rgb.txt").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        let e = parse_frames("1.0 a.png\n1.0 b.png\n", "rgb.txt").unwrap_err();
        assert!(e.to_string().contains("not after"), "{e}");
        assert!(parse_frames("# nothing\n", "rgb.txt").is_err());
        assert!(parse_frames("x a.png\n", "rgb.txt").is_err());
        assert!(parse_poses("1 0 0 0 0 0 0\n", "gt").is_err());
        assert!(parse_poses("1 0 0 0 0 0 0 0\n", "gt").is_err());
        assert!(parse_poses("1 0 0 nan 0 0 0 1\n", "gt").is_err());
    }

    #[test]
    fn nearest_within_tolerance() {
        let mk = |t: f64| TimedPose {
            time: t,
            position: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
        };
        let p: Vec<_> = [0.0, 0.01, 0.02, 0.03].into_iter().map(mk).collect();
        assert_eq!(nearest(&p, 0.012, 0.02), Some(1));
        assert_eq!(nearest(&p, 0.018, 0.02), Some(2));
        assert_eq!(nearest(&p, -0.01, 0.02), Some(0));
        assert_eq!(nearest(&p, 0.1, 0.02), None);
        assert_eq!(nearest(&[], 0.0, 0.02), None);
    }
}
