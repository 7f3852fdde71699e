//! `walkvision map build / info` on a synthesised TUM RGB-D folder: depth of a box room
//! rendered analytically, 16-bit PNGs, ROS camera_info YAML, TUM ground truth; the map agrees
//! with the room; bad folders are refused with the culprit named and nothing written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};

const W: usize = 160;
const H: usize = 120;
const F: f64 = 131.25;

fn exe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_walkvision"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wv-map-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Distance to the first surface of a 4 x 3 x 2.5 m room with a 0.5 m box at (3, 1.5).
fn cast(o: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
    let (rlo, rhi) = (Vector3::new(0.0, 0.0, 0.0), Vector3::new(4.0, 3.0, 2.5));
    let mut t = f64::INFINITY;
    for a in 0..3 {
        if d[a] > 0.0 {
            t = t.min((rhi[a] - o[a]) / d[a]);
        } else if d[a] < 0.0 {
            t = t.min((rlo[a] - o[a]) / d[a]);
        }
    }
    let (blo, bhi) = (Vector3::new(2.75, 1.25, 0.0), Vector3::new(3.25, 1.75, 0.5));
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for a in 0..3 {
        if d[a].abs() < 1e-15 {
            if o[a] < blo[a] || o[a] > bhi[a] {
                t0 = f64::INFINITY;
            }
        } else {
            let (s0, s1) = ((blo[a] - o[a]) / d[a], (bhi[a] - o[a]) / d[a]);
            t0 = t0.max(s0.min(s1));
            t1 = t1.min(s0.max(s1));
        }
    }
    if t0 <= t1 { t.min(t0) } else { t }
}

fn pose(yaw: f64) -> Isometry3<f64> {
    let body = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), 0.3);
    let optical = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    Isometry3::from_parts(
        Vector3::new(1.5, 1.5, 1.0).into(),
        UnitQuaternion::from_matrix(&(body.matrix() * optical)),
    )
}

fn depth_png(pose: &Isometry3<f64>, blank: bool) -> Vec<u8> {
    let o = pose.translation.vector;
    let mut raw = vec![0u16; W * H];
    if !blank {
        for v in 0..H {
            for u in 0..W {
                let ray = Vector3::new((u as f64 - 79.5) / F, (v as f64 - 59.5) / F, 1.0);
                let dir = pose.rotation * ray;
                let z = cast(&o, &dir.normalize()) / dir.norm();
                raw[v * W + u] = (z * 5000.0).round() as u16;
            }
        }
    }
    let img = camera::Image::from_vec(W, H, raw).unwrap();
    camera::formats::encode_png_gray16(&img).unwrap()
}

const CAMERA_YAML: &str = "image_width: 160
image_height: 120
camera_name: depth
camera_matrix:
  rows: 3
  cols: 3
  data: [131.25, 0, 79.5, 0, 131.25, 59.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0, 0, 0, 0, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [131.25, 0, 79.5, 0, 0, 131.25, 59.5, 0, 0, 0, 1, 0]
";

/// Writes a dataset: 8 frames around the room, ground truth at 100 Hz except around the
/// last frame (so it is skipped).
fn dataset(dir: &Path, blank: bool) {
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let mut depth_txt = String::from("# depth maps\n# file: synthetic\n# timestamp filename\n");
    let mut gt = String::from("# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n");
    let frames = 8;
    for i in 0..frames {
        let t = 100.0 + f64::from(i);
        let p = pose(f64::from(i) * std::f64::consts::TAU / 7.0);
        let name = format!("depth/{t:.6}.png");
        std::fs::write(dir.join(&name), depth_png(&p, blank)).unwrap();
        depth_txt.push_str(&format!("{t:.6} {name}\n"));
        if i + 1 < frames {
            // Two samples 10 ms apart around the frame, with the same pose.
            for dt in [-0.004, 0.006] {
                let q = p.rotation.coords; // (x, y, z, w) storage = TUM order
                let tr = p.translation.vector;
                gt.push_str(&format!(
                    "{:.4} {} {} {} {} {} {} {}\n",
                    t + dt,
                    tr.x,
                    tr.y,
                    tr.z,
                    q[0],
                    q[1],
                    q[2],
                    q[3]
                ));
            }
        }
    }
    std::fs::write(dir.join("depth.txt"), depth_txt).unwrap();
    std::fs::write(dir.join("groundtruth.txt"), gt).unwrap();
    std::fs::write(dir.join("camera.yaml"), CAMERA_YAML).unwrap();
}

fn build(dir: &Path, out: &Path, extra: &[&str]) -> Output {
    exe()
        .args(["map", "build", "--resolution", "0.05", "--frames"])
        .arg(dir)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("run")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn map_build_from_a_tum_folder_agrees_with_the_room() {
    let dir = tmp("room");
    dataset(&dir.join("seq"), false);
    let out = dir.join("maps/room.bt");
    let ply = dir.join("maps/room.ply");
    let png = dir.join("maps/room.png");
    let o = build(
        &dir.join("seq"),
        &out,
        &[
            "--ply",
            ply.to_str().unwrap(),
            "--png",
            png.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("8 frames: 7 inserted, 1 skipped"), "{t}");
    let map = world::read_bt(
        std::io::BufReader::new(std::fs::File::open(&out).unwrap()),
        world::DEFAULT_MAX_READ_VOXELS,
    )
    .unwrap();
    assert_eq!(map.resolution(), 0.05);
    // Every occupied voxel is within one voxel of a wall, the floor, the ceiling or the box.
    let occ = map.occupied_keys();
    assert!(occ.len() > 2000, "{}", occ.len());
    let on_surface = |p: Point3<f64>| {
        let walls = [p.x, 4.0 - p.x, p.y, 3.0 - p.y, p.z, 2.5 - p.z]
            .iter()
            .fold(f64::INFINITY, |m, d| m.min(d.abs()));
        let inside_box_shell = p.x > 2.7 && p.x < 3.3 && p.y > 1.2 && p.y < 1.8 && p.z < 0.55;
        walls <= 0.05 || inside_box_shell
    };
    let good = occ
        .iter()
        .filter(|k| on_surface(map.center_of(**k)))
        .count();
    assert!(
        good as f64 >= 0.95 * occ.len() as f64,
        "{good} of {}",
        occ.len()
    );
    assert_eq!(
        map.state_at(&Point3::new(1.5, 1.5, 1.0)),
        world::Occupancy::Free
    );
    assert!(std::fs::read_to_string(&ply).unwrap().starts_with("ply\n"));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));

    let o = exe().args(["map", "info"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("resolution 0.05 m"), "{t}");
    assert!(t.contains(&format!("{} occupied voxels", occ.len())), "{t}");
    assert!(t.contains("occupied bounding box"), "{t}");

    // A real TUM fr1 folder has no camera.yaml: refused with a hint, accepted with the flag.
    std::fs::remove_file(dir.join("seq/camera.yaml")).unwrap();
    let o = build(&dir.join("seq"), &dir.join("fr1.bt"), &[]);
    assert!(!o.status.success());
    assert!(text(&o).contains("--tum-intrinsics"), "{}", text(&o));
    let o = build(
        &dir.join("seq"),
        &dir.join("fr1.bt"),
        &["--tum-intrinsics", "fr1"],
    );
    assert!(o.status.success(), "{}", text(&o));
}

fn assert_nothing_written(dir: &Path, out: &Path) {
    assert!(!out.exists(), "{} was written", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn bad_folders_are_refused_and_nothing_is_written() {
    // Missing frame.
    let dir = tmp("missing");
    dataset(&dir, false);
    let gone = std::fs::read_dir(dir.join("depth"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .min()
        .unwrap();
    std::fs::remove_file(&gone).unwrap();
    let out = dir.join("map.bt");
    let o = build(&dir, &out, &[]);
    assert!(!o.status.success());
    let name = gone.file_name().unwrap().to_string_lossy().to_string();
    assert!(text(&o).contains(&name), "{}", text(&o));
    assert_nothing_written(&dir, &out);

    // Unreadable frame.
    std::fs::write(&gone, b"not a png").unwrap();
    let o = build(&dir, &out, &[]);
    assert!(text(&o).contains("not a readable PNG"), "{}", text(&o));
    assert_nothing_written(&dir, &out);

    // Poses out of order.
    let dir = tmp("order");
    dataset(&dir, false);
    let gt = std::fs::read_to_string(dir.join("groundtruth.txt")).unwrap();
    let mut lines: Vec<&str> = gt.lines().collect();
    lines.swap(4, 5);
    std::fs::write(dir.join("groundtruth.txt"), lines.join("\n")).unwrap();
    let out = dir.join("map.bt");
    let o = build(&dir, &out, &[]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("groundtruth.txt:6: poses out of order"),
        "{}",
        text(&o)
    );
    assert_nothing_written(&dir, &out);

    // No reading anywhere: an empty map.
    let dir = tmp("empty");
    dataset(&dir, true);
    let out = dir.join("map.bt");
    let o = build(&dir, &out, &[]);
    assert!(!o.status.success());
    assert!(text(&o).contains("the map is empty"), "{}", text(&o));
    assert_nothing_written(&dir, &out);

    // A .bt that is not one.
    std::fs::write(
        dir.join("bad.bt"),
        b"# Octomap OcTree binary file\nid OcTree\n",
    )
    .unwrap();
    let o = exe()
        .args(["map", "info"])
        .arg(dir.join("bad.bt"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(text(&o).contains("header ends before"), "{}", text(&o));
}
