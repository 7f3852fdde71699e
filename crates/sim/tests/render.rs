//! Rendering: exact depth against analytic ray casts, projection, ids, stereo baseline,
//! determinism, distortion, noise and bad input.

use camera::{Distortion, PinholeCamera};
use model::Se3;
use nalgebra::{Rotation3, Vector2, Vector3};
use sim::camera::body_from_optical;
use sim::render::{Frame, Renderer, View};
use sim::{Scene, Simulator};

fn no_files(p: &std::path::Path) -> Result<Vec<u8>, String> {
    Err(format!("no file {}", p.display()))
}

/// Optical pose of a camera at `c` with heading `yaw` and downward `pitch`.
fn look(c: Vector3<f64>, yaw: f64, pitch: f64) -> Se3 {
    let body = Rotation3::from_euler_angles(0.0, pitch, yaw);
    Se3::new(body.matrix() * body_from_optical(), c)
}

const ROOM: &str = r#"
[ground]
appearance = { texture = "wood", texture_seed = 1 }
[[wall]]
name = "north"
position = [4.0, 0.0, 0.0]
yaw = 1.5707963267948966
width = 8.0
height = 2.5
thickness = 0.1
door_width = 1.0
door_height = 2.0
door_offset = 0.7
appearance = { texture = "plaster" }
[[wall]]
name = "west"
position = [0.0, 3.0, 0.0]
width = 8.0
height = 2.5
thickness = 0.1
appearance = { texture = "bricks", texture_scale = 2.0 }
[[box]]
name = "table"
size = [0.8, 1.2, 0.05]
position = [2.0, 0.3, 0.72]
rpy = [0.0, 0.0, 0.3]
appearance = { texture = "noise" }
[[box]]
name = "crate"
size = [0.4, 0.4, 0.4]
position = [2.5, -0.8, 0.2]
rpy = [0.1, 0.2, -0.4]
appearance = { texture = "speckle" }
[[box]]
name = "post"
size = [0.1, 0.1, 1.8]
position = [1.5, 1.0, 0.9]
"#;

/// Analytic first hit along `o + t d` (t = optical depth when `d` has unit optical z)
/// against the ground `z = 0` and the scene's boxes: (t, id).
fn cast(scene: &Scene, o: &Vector3<f64>, d: &Vector3<f64>) -> (f64, u32) {
    let hit = cast_face(scene, o, d);
    (hit.0, hit.1)
}

/// The first hit `(t, id, face)`; nothing beyond the views' far distance (50 m).
fn cast_face(scene: &Scene, o: &Vector3<f64>, d: &Vector3<f64>) -> (f64, u32, usize) {
    let hit = cast_all(scene, o, d);
    if hit.0 > 50.0 {
        (f64::INFINITY, 0, 0)
    } else {
        hit
    }
}

fn cast_all(scene: &Scene, o: &Vector3<f64>, d: &Vector3<f64>) -> (f64, u32, usize) {
    let mut best = (f64::INFINITY, 0u32, 0usize);
    if d.z < 0.0 && o.z > 0.0 {
        best = (-o.z / d.z, 1, 0);
    }
    for (k, b) in scene.all_static_boxes().iter().enumerate() {
        let r = Rotation3::from_euler_angles(b.rpy[0], b.rpy[1], b.rpy[2]);
        let ol = r.inverse() * (o - Vector3::from(b.position));
        let dl = r.inverse() * d;
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        let mut face = 0;
        for a in 0..3 {
            let h = 0.5 * b.size[a];
            if dl[a].abs() < 1e-15 {
                if ol[a].abs() > h {
                    t0 = f64::INFINITY;
                }
                continue;
            }
            let (ta, tb) = ((-h - ol[a]) / dl[a], (h - ol[a]) / dl[a]);
            if ta.min(tb) > t0 {
                t0 = ta.min(tb);
                face = 2 * a + usize::from(ta > tb);
            }
            t1 = t1.min(ta.max(tb));
        }
        if t0 <= t1 && t0 > 0.0 && t0 < best.0 {
            best = (t0, 2 + k as u32, face);
        }
    }
    best
}

fn pinhole(w: usize, h: usize, f: f64) -> PinholeCamera {
    PinholeCamera {
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
        distortion: Distortion::None,
    }
}

fn ray_world(pose: &Se3, cam: &PinholeCamera, u: f64, v: f64) -> Vector3<f64> {
    let r = cam.ray(Vector2::new(u, v)).unwrap();
    pose.rot * r
}

fn room() -> (Scene, Simulator, Renderer) {
    let scene = Scene::from_toml_str(ROOM).unwrap();
    let sim = Simulator::new(&scene, 0).unwrap();
    let r = Renderer::new(&scene, &sim, &mut no_files).unwrap();
    (scene, sim, r)
}

#[test]
fn depth_and_ids_match_analytic_ray_casts_at_every_pixel() {
    let (scene, _sim, mut r) = room();
    let cam = pinhole(320, 240, 250.0);
    let mut view = View::new(cam, 0.05, 50.0, 0.0, 0, "test").unwrap();
    let mut frame = Frame::new(1, 1);
    for (k, pose) in [
        look(Vector3::new(0.3, -0.2, 1.3), 0.15, 0.35),
        look(Vector3::new(1.0, 1.5, 0.6), -0.5, 0.1),
        look(Vector3::new(2.0, -1.5, 1.8), 0.9, 0.6),
    ]
    .iter()
    .enumerate()
    {
        r.render_view(&mut view, pose, 0.0, &mut frame);
        let (mut checked, mut edge) = (0, 0);
        let mut worst: f64 = 0.0;
        for v in 0..cam.height {
            for u in 0..cam.width {
                let d = ray_world(pose, &cam, u as f64, v as f64);
                let (t, id, face) = cast_face(&scene, &pose.trans, &d);
                let got_id = *frame.ids.get(u, v).unwrap();
                let got = *frame.depth.get(u, v).unwrap() as f64;
                // Whether the analytic surface (id and face) is the same within 0.01 px.
                let stable = || {
                    [(0.01, 0.0), (-0.01, 0.0), (0.0, 0.01), (0.0, -0.01)]
                        .iter()
                        .all(|(du, dv)| {
                            let d = ray_world(pose, &cam, u as f64 + du, v as f64 + dv);
                            let h = cast_face(&scene, &pose.trans, &d);
                            (h.1, h.2) == (id, face)
                        })
                };
                if got_id != id {
                    // Allowed only where the analytic answer changes within 0.01 px.
                    assert!(
                        !stable(),
                        "view {k} pixel ({u}, {v}): id {got_id} ({:?}), analytic {id} ({:?})",
                        r.id_name(got_id),
                        r.id_name(id)
                    );
                    edge += 1;
                    continue;
                }
                if t.is_finite() {
                    let err = (got - t).abs();
                    // 1e-6 m; beyond 8 m the f32 of the depth image itself rounds by up
                    // to 2^-24 of the value (2.7e-6 m at 45 m).
                    let tol = 1e-6f64.max(t * 0.6e-7);
                    if err > tol && !stable() {
                        // Another face of the same box, within 0.01 px of their edge.
                        edge += 1;
                        continue;
                    }
                    if t < 8.0 {
                        worst = worst.max(err);
                    }
                    assert!(err <= tol, "view {k} ({u}, {v}): depth {got} vs {t}");
                    checked += 1;
                } else {
                    assert!(got.is_infinite());
                }
            }
        }
        assert!(checked > cam.width * cam.height / 2, "{checked}");
        assert!(
            edge < 20,
            "view {k}: {edge} pixels within 0.01 px of an edge"
        );
        eprintln!(
            "view {k}: {checked} pixels, worst depth error below 8 m {worst:e} m, {edge} edge pixels"
        );
    }
}

#[test]
fn ids_are_named_in_scene_order() {
    let (_scene, _sim, r) = room();
    let names = r.id_names();
    assert_eq!(names[0], "none");
    assert_eq!(names[1], "ground");
    assert_eq!(names[2], "box:table");
    assert_eq!(names[3], "box:crate");
    assert_eq!(names[4], "box:post");
    assert_eq!(names[5], "wall:north.left");
    assert_eq!(r.id_name(names.len() as u32), None);
}

#[test]
fn reconstructed_points_lie_on_the_surfaces_and_texture_edges_project_within_a_tenth_of_a_pixel() {
    // A wall facing the camera with a checker of 8 squares per 1 m tile.
    let text = r#"
[[box]]
name = "board"
size = [0.1, 4.0, 3.0]
position = [3.05, 0.0, 1.0]
appearance = { color = [1.0, 1.0, 1.0, 1.0], texture = "checker", texture_scale = 8.0 }
"#;
    let scene = Scene::from_toml_str(text).unwrap();
    let sim = Simulator::new(&scene, 0).unwrap();
    let mut r = Renderer::new(&scene, &sim, &mut no_files).unwrap();
    r.ambient = 1.0;
    let cam = pinhole(640, 480, 554.3);
    let mut view = View::new(cam, 0.05, 50.0, 0.0, 0, "test").unwrap();
    let pose = look(Vector3::new(0.0, 0.013, 1.0), 0.0, 0.0);
    let mut frame = Frame::new(1, 1);
    r.render_view(&mut view, &pose, 0.0, &mut frame);
    // Depth: the face x = 3.0 is at optical z = 3.0 everywhere.
    for v in 0..cam.height {
        for u in 0..cam.width {
            let z = *frame.depth.get(u, v).unwrap() as f64;
            if *frame.ids.get(u, v).unwrap() == 2 {
                assert!((z - 3.0).abs() < 1e-6, "({u}, {v}) {z}");
            }
        }
    }
    // Vertical checker edges at world y = k (squares of 8 m / 8; box-local y = world y):
    // optical x = -(y - 0.013), so u = fx (-(y - 0.013)) / 3 + cx. The texels (8 m / 512
    // = 2.9 px at 3 m) are wider than two pixels, so the bilinear ramp across an edge is
    // sampled by both pixels beside it and the mid-level crossing locates the edge.
    let mut worst: f64 = 0.0;
    let mut n = 0;
    for v in (20..460).step_by(5) {
        let row: Vec<f64> = (0..cam.width)
            .map(|u| frame.rgb.get(u, v).unwrap()[0] as f64)
            .collect();
        let (lo, hi) = (0.35 * 255.0, 255.0);
        let mid = 0.5 * (lo + hi);
        for u in 1..cam.width - 2 {
            let (a, b) = (row[u] - mid, row[u + 1] - mid);
            if (a < 0.0) != (b < 0.0) && (row[u] - row[u + 1]).abs() > 25.0 {
                let found = u as f64 + a / (a - b);
                // Nearest analytic edge.
                let y_world = -(found - cam.cx) * 3.0 / cam.fx + 0.013;
                let k = y_world.round();
                let expect = cam.fx * (-(k - 0.013)) / 3.0 + cam.cx;
                worst = worst.max((found - expect).abs());
                n += 1;
            }
        }
    }
    assert!(n > 150, "{n} edges");
    assert!(worst < 0.1, "worst texture edge offset {worst} px");
    eprintln!("{n} checker edges, worst offset {worst:.4} px");
}

#[test]
fn box_corners_project_where_the_silhouette_turns() {
    let text = r#"
[[box]]
name = "cube"
size = [0.3, 0.3, 0.3]
position = [2.0, 0.1, 1.0]
rpy = [0.3, 0.5, 0.2]
"#;
    let scene = Scene::from_toml_str(text).unwrap();
    let sim = Simulator::new(&scene, 0).unwrap();
    let mut r = Renderer::new(&scene, &sim, &mut no_files).unwrap();
    let cam = pinhole(320, 240, 300.0);
    let mut view = View::new(cam, 0.05, 50.0, 0.0, 0, "test").unwrap();
    let pose = look(Vector3::new(0.0, 0.0, 1.1), 0.05, 0.02);
    let mut frame = Frame::new(1, 1);
    r.render_view(&mut view, &pose, 0.0, &mut frame);
    // Every corner's projection: pixels more than 0.6 px inside the projected hull are
    // the cube; the rendered cube's pixel area equals the hull's area to within its
    // perimeter x 0.5 px.
    let rot = Rotation3::from_euler_angles(0.3, 0.5, 0.2);
    let mut pts = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                let pw = rot * Vector3::new(0.15 * sx, 0.15 * sy, 0.15 * sz)
                    + Vector3::new(2.0, 0.1, 1.0);
                let pc = pose.act_inv_point(&pw);
                pts.push(cam.project(&pc).unwrap());
            }
        }
    }
    // Convex hull (gift wrapping).
    let mut hull = Vec::new();
    let start = (0..8)
        .min_by(|&a, &b| pts[a].x.partial_cmp(&pts[b].x).unwrap())
        .unwrap();
    let mut p = start;
    loop {
        hull.push(pts[p]);
        let mut q = (p + 1) % 8;
        for k in 0..8 {
            let (a, b) = (pts[q] - pts[p], pts[k] - pts[p]);
            if a.x * b.y - a.y * b.x < 0.0 {
                q = k;
            }
        }
        p = q;
        if p == start {
            break;
        }
    }
    let dist_inside = |x: f64, y: f64| -> f64 {
        // Signed distance to the hull (positive inside), for a consistently wound hull.
        let mut dmin = f64::INFINITY;
        let m = hull.len();
        let area: f64 = (0..m)
            .map(|i| {
                let (a, b) = (hull[i], hull[(i + 1) % m]);
                a.x * b.y - a.y * b.x
            })
            .sum();
        for i in 0..m {
            let (a, b) = (hull[i], hull[(i + 1) % m]);
            let e = b - a;
            let d = (e.x * (y - a.y) - e.y * (x - a.x)) / e.norm() * area.signum();
            dmin = dmin.min(d);
        }
        dmin
    };
    let mut inside = 0;
    for v in 0..cam.height {
        for u in 0..cam.width {
            let d = dist_inside(u as f64, v as f64);
            let id = *frame.ids.get(u, v).unwrap();
            if d > 0.1 {
                assert_eq!(id, 2, "({u}, {v}) is {d} px inside the projected cube");
                inside += 1;
            } else if d < -0.1 {
                assert_ne!(id, 2, "({u}, {v}) is {} px outside the projected cube", -d);
            }
        }
    }
    assert!(inside > 500, "{inside}");
}

#[test]
fn stereo_pair_disparity_is_f_b_over_z() {
    let (_scene, _sim, mut r) = room();
    let cam = pinhole(320, 240, 280.0);
    let b = 0.144;
    let mut view = View::new(cam, 0.05, 50.0, 0.0, 0, "test").unwrap();
    let left = look(Vector3::new(0.2, 0.0, 1.2), 0.0, 0.0);
    let right = Se3::new(left.rot, left.trans + left.rot * Vector3::new(b, 0.0, 0.0));
    let (mut fl, mut fr) = (Frame::new(1, 1), Frame::new(1, 1));
    r.render_view(&mut view, &left, 0.0, &mut fl);
    r.render_view(&mut view, &right, 0.0, &mut fr);
    let (mut good, mut total) = (0, 0);
    for v in 0..cam.height {
        for u in 0..cam.width {
            let z = *fl.depth.get(u, v).unwrap() as f64;
            if !z.is_finite() {
                continue;
            }
            // The 3-D point of the left pixel, seen by the right camera.
            let p = Vector3::new(
                (u as f64 - cam.cx) / cam.fx * z,
                (v as f64 - cam.cy) / cam.fy * z,
                z,
            );
            let ur = cam.fx * (p.x - b) / p.z + cam.cx;
            assert!((u as f64 - ur - cam.fx * b / z).abs() < 1e-9);
            if ur < 0.0 || ur > (cam.width - 1) as f64 {
                continue;
            }
            total += 1;
            // Linear interpolation of the right depth along the row at ur.
            let (u0, f) = (ur.floor() as usize, ur - ur.floor());
            let u1 = (u0 + 1).min(cam.width - 1);
            let (za, zb) = (
                *fr.depth.get(u0, v).unwrap() as f64,
                *fr.depth.get(u1, v).unwrap() as f64,
            );
            let same =
                fr.ids.get(u0, v) == fl.ids.get(u, v) && fr.ids.get(u1, v) == fl.ids.get(u, v);
            if same && (za + f * (zb - za) - z).abs() < 2e-3 * z {
                good += 1;
            }
        }
    }
    let frac = good as f64 / total as f64;
    assert!(
        frac > 0.97,
        "{good} of {total} left pixels found in the right image at d = f B / Z"
    );
}

fn robot_scene() -> Scene {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenes/empty_room.toml");
    Scene::from_file(path).unwrap()
}

#[test]
fn robot_stereo_pair_is_parallel_with_the_urdf_baseline_and_synchronised() {
    let scene = robot_scene();
    let sim = Simulator::new(&scene, 0).unwrap();
    let mut r = Renderer::new(&scene, &sim, &mut no_files).unwrap();
    let (l, rr) = (
        r.camera_index("left").unwrap(),
        r.camera_index("right").unwrap(),
    );
    let e = r.stereo_extrinsics(l, rr);
    assert!(e.is_parallel(1e-9), "{e:?}");
    assert!((e.baseline() - 0.144).abs() < 1e-12, "{}", e.baseline());
    let cal = r.stereo_calibration(l, rr).unwrap();
    assert!((cal.baseline() - 0.144).abs() < 1e-12);
    assert!(e.to_yaml().contains("baseline: 0.144000000"));
    let mut frames = Vec::new();
    r.render(&sim, &mut frames);
    assert_eq!(frames.len(), 3);
    // The floor is seen, and the stereo depths agree along d = f B / Z.
    let f = &scene.cameras[l];
    let (fl, fr) = (&frames[l], &frames[rr]);
    let (mut good, mut total) = (0, 0);
    for v in (0..480).step_by(4) {
        for u in (0..640).step_by(4) {
            let z = *fl.depth.get(u, v).unwrap() as f64;
            if !z.is_finite() {
                continue;
            }
            let ur = u as f64 - f.fx * 0.144 / z;
            if ur < 0.0 {
                continue;
            }
            total += 1;
            let zr = *fr.depth.get(ur.round() as usize, v).unwrap() as f64;
            if (zr - z).abs() < 0.01 * z {
                good += 1;
            }
        }
    }
    assert!(
        total > 1000 && good as f64 > 0.95 * total as f64,
        "{good}/{total}"
    );
}

#[test]
fn the_robot_sees_its_own_body_and_ids_name_robot_links() {
    let scene = robot_scene();
    let mut sim = Simulator::new(&scene, 0).unwrap();
    // Arms raised forward (shoulder pitch -1.2 rad): the hands come into view.
    let robot = sim.robot.as_mut().unwrap();
    for j in ["RARM_JOINT0", "LARM_JOINT0"] {
        let k = robot.model.names.iter().position(|n| n == j).unwrap();
        let iq = robot.model.idx_q[k];
        robot.q[iq] = -1.2;
    }
    let mut r = Renderer::new(&scene, &sim, &mut no_files).unwrap();
    let mut frames = Vec::new();
    r.render(&sim, &mut frames);
    // The wide camera looks down past the chest: the hands (wrist and gripper links).
    let w = r.camera_index("wide").unwrap();
    let robot_px = frames[w]
        .ids
        .data()
        .iter()
        .filter(|&&id| r.id_name(id).is_some_and(|n| n.starts_with("robot:")))
        .count();
    let floor_px = frames[w].ids.data().iter().filter(|&&id| id == 1).count();
    assert!(floor_px > 1000, "{floor_px}");
    assert!(robot_px > 500, "{robot_px}");
    let hand_px = frames[w]
        .ids
        .data()
        .iter()
        .filter(|&&id| {
            r.id_name(id)
                .is_some_and(|n| n.contains("ARM_LINK6") || n.contains("ARM_LINK5"))
        })
        .count();
    assert!(hand_px > 50, "{hand_px}");
    eprintln!("wide camera: {robot_px} robot pixels, {floor_px} floor pixels");
}

#[test]
fn rendering_is_bit_identical_across_runs_thread_counts_and_instruction_sets() {
    let mut scene = robot_scene();
    for c in &mut scene.cameras {
        c.noise_std = 3.0;
    }
    scene.cameras[2].distortion = Some([-0.25, 0.07, 0.001, -0.0005, 0.0]);
    let sim = Simulator::new(&scene, 0).unwrap();
    let run = |threads: usize, portable: bool| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut r = Renderer::new(&scene, &sim, &mut no_files).unwrap();
            r.set_portable(portable);
            let mut frames = Vec::new();
            r.render(&sim, &mut frames);
            frames
        })
    };
    let a = run(1, false);
    let b = run(2, false);
    let c = run(3, false);
    assert_eq!(a, b);
    assert_eq!(a, c);
    assert_eq!(a, run(2, false));
    // The baseline instruction set gives the same images as AVX2 (where the CPU has it).
    assert_eq!(a, run(2, true));
}

#[test]
fn distorted_render_matches_the_distortion_model() {
    let (scene, _sim, mut r) = room();
    let d = Distortion::PlumbBob {
        k1: -0.28,
        k2: 0.08,
        p1: 0.0012,
        p2: -0.0007,
        k3: 0.0,
    };
    let cam = pinhole(320, 240, 200.0).with_distortion(d);
    let mut view = View::new(cam, 0.05, 50.0, 0.0, 0, "test").unwrap();
    assert!(view.canvas().width > cam.width);
    let pose = look(Vector3::new(0.3, -0.2, 1.3), 0.15, 0.35);
    let mut frame = Frame::new(1, 1);
    r.render_view(&mut view, &pose, 0.0, &mut frame);
    let mut bad = 0;
    for v in 0..cam.height {
        for u in 0..cam.width {
            // The ray of the distorted pixel (the camera model's inverse).
            let dw = ray_world(&pose, &cam, u as f64, v as f64);
            let (t, id, face) = cast_face(&scene, &pose.trans, &dw);
            let got = *frame.ids.get(u, v).unwrap();
            let z = *frame.depth.get(u, v).unwrap() as f64;
            let same_face_around = [(0.7, 0.0), (-0.7, 0.0), (0.0, 0.7), (0.0, -0.7)]
                .iter()
                .all(|(du, dv)| {
                    let dw = ray_world(&pose, &cam, u as f64 + du, v as f64 + dv);
                    let h = cast_face(&scene, &pose.trans, &dw);
                    (h.1, h.2) == (id, face)
                });
            if got == id {
                // Nearest-sampled depth: a ray within half a canvas pixel.
                if t < 10.0 && same_face_around {
                    assert!((z - t).abs() < 0.02 * t, "({u}, {v}) {z} vs {t}");
                }
                continue;
            }
            // A different id only next to an edge (within one canvas pixel).
            let near_edge = [(0.7, 0.0), (-0.7, 0.0), (0.0, 0.7), (0.0, -0.7)]
                .iter()
                .any(|(du, dv)| {
                    let dw = ray_world(&pose, &cam, u as f64 + du, v as f64 + dv);
                    cast(&scene, &pose.trans, &dw).1 != id
                });
            assert!(near_edge, "({u}, {v}): id {got}, model says {id}");
            bad += 1;
        }
    }
    assert!(bad < 400, "{bad}");
    // Round trip: a world point projected through the distorted model lands on a pixel
    // whose depth reconstructs it.
    let p_world = Vector3::new(3.95, -1.2, 1.1);
    let pc = pose.act_inv_point(&p_world);
    let px = cam.project(&pc).unwrap();
    let (u, v) = (px.x.round() as usize, px.y.round() as usize);
    let z = *frame.depth.get(u, v).unwrap() as f64;
    assert!((z - pc.z).abs() < 0.02, "{z} vs {}", pc.z);
}

#[test]
fn pixel_noise_is_seeded_and_has_the_declared_deviation() {
    let (_scene, _sim, mut r) = room();
    let cam = pinhole(320, 240, 250.0);
    let pose = look(Vector3::new(0.3, -0.2, 1.3), 0.15, 0.35);
    let mut clean = View::new(cam, 0.05, 50.0, 0.0, 0, "test").unwrap();
    let mut noisy = View::new(cam, 0.05, 50.0, 4.0, 7, "test").unwrap();
    let (mut a, mut b, mut c) = (Frame::new(1, 1), Frame::new(1, 1), Frame::new(1, 1));
    r.render_view(&mut clean, &pose, 0.0, &mut a);
    r.render_view(&mut noisy, &pose, 0.0, &mut b);
    r.render_view(&mut noisy, &pose, 0.0, &mut c);
    assert_eq!(b, c);
    let mut d = Frame::new(1, 1);
    r.render_view(&mut noisy, &pose, 1.0 / 30.0, &mut d);
    assert_ne!(b.rgb, d.rgb);
    let (mut s2, mut n) = (0.0, 0);
    for (p, q) in a.rgb.data().iter().zip(b.rgb.data()) {
        for k in 0..3 {
            if p[k] > 20 && p[k] < 235 {
                let e = q[k] as f64 - p[k] as f64;
                s2 += e * e;
                n += 1;
            }
        }
    }
    let std = (s2 / n as f64).sqrt();
    assert!((std - 4.0).abs() < 0.15, "{std}");
    assert_eq!(a.depth, b.depth);
}

#[test]
fn bad_input_names_the_key() {
    let t = "[[box]]\nsize = [1,1,1]\nposition = [0,0,1]\nappearance = { texture = \"marble\" }\n";
    let e = Scene::from_toml_str(t).unwrap_err();
    assert!(e.to_string().contains("box[0].appearance.texture"), "{e}");
    let t = "[[box]]\nsize = [1,1,1]\nposition = [0,0,1]\nappearance = { texture_scale = -1.0 }\n";
    let e = Scene::from_toml_str(t).unwrap_err();
    assert!(
        e.to_string().contains("box[0].appearance.texture_scale"),
        "{e}"
    );
    let t = "[[sphere]]\nradius = 0.2\nposition = [0,0,1]\nappearance = { texture_image = \"missing.png\" }\n";
    let scene = Scene::from_toml_str(t).unwrap();
    let sim = Simulator::new(&scene, 0).unwrap();
    let e = Renderer::new(&scene, &sim, &mut no_files).unwrap_err();
    assert!(
        e.to_string().contains("sphere[0].appearance.texture_image"),
        "{e}"
    );
    assert!(e.to_string().contains("missing.png"), "{e}");
    // Undecodable image.
    let e = Renderer::new(&scene, &sim, &mut |_p: &std::path::Path| {
        Ok(b"junk".to_vec())
    })
    .unwrap_err();
    assert!(
        e.to_string().contains("sphere[0].appearance.texture_image"),
        "{e}"
    );
    // A camera frame the robot does not have.
    let mut scene = robot_scene();
    let sim = Simulator::new(&scene, 0).unwrap();
    scene.cameras[1].frame = "camera_nowhere".into();
    let e = Renderer::new(&scene, &sim, &mut no_files).unwrap_err();
    assert!(e.to_string().contains("camera[1].frame"), "{e}");
    assert!(e.to_string().contains("camera_nowhere"), "{e}");
    // Cameras without a robot.
    let t = "[[camera]]\nname = \"c\"\nframe = \"head\"\nfx = 100\nfy = 100\ncx = 50\ncy = 50\nwidth = 100\nheight = 100\nrate = 30\n";
    let scene = Scene::from_toml_str(t).unwrap();
    let sim = Simulator::new(&scene, 0).unwrap();
    let e = Renderer::new(&scene, &sim, &mut no_files).unwrap_err();
    assert!(e.to_string().contains("camera[0].frame"), "{e}");
    // Camera values.
    let t2 = t.replace("rate = 30\n", "rate = 30\nnear = 2.0\nfar = 1.0\n");
    let e = Scene::from_toml_str(&t2).unwrap_err();
    assert!(e.to_string().contains("camera[0].far"), "{e}");
}

#[test]
fn image_textures_are_tiled_at_their_metric_scale() {
    // A 2 x 2 image: red, green / blue, white; on the ground at 0.5 m per tile.
    let img = camera::RgbImage::from_vec(
        2,
        2,
        vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]],
    )
    .unwrap();
    let png = camera::formats::encode_png_rgb(&img).unwrap();
    let t = "[ground]\nappearance = { color = [1,1,1,1], texture_image = \"tile.png\", texture_scale = 0.5 }\n";
    let scene = Scene::from_toml_str(t).unwrap();
    let sim = Simulator::new(&scene, 0).unwrap();
    let mut r = Renderer::new(&scene, &sim, &mut |_p: &std::path::Path| Ok(png.clone())).unwrap();
    r.ambient = 1.0;
    // Looking straight down from 1 m: optical x = world -y? (yaw 0, pitch 90 deg).
    let cam = pinhole(201, 201, 200.0);
    let mut view = View::new(cam, 0.05, 50.0, 0.0, 0, "test").unwrap();
    let pose = look(
        Vector3::new(0.0, 0.0, 1.0),
        0.0,
        std::f64::consts::FRAC_PI_2,
    );
    let mut frame = Frame::new(1, 1);
    r.render_view(&mut view, &pose, 0.0, &mut frame);
    // World (x, y) = (0.125, 0.125) + k 0.5 is the centre of texel (0, 0) (red) of a tile.
    for (x, y, want) in [
        (0.125, 0.125, [255, 0, 0]),
        (0.375, 0.125, [0, 255, 0]),
        (0.125, 0.375, [0, 0, 255]),
        (-0.125, -0.125, [255, 255, 255]),
    ] {
        let pc = pose.act_inv_point(&Vector3::new(x, y, 0.0));
        let px = cam.project(&pc).unwrap();
        let got = *frame
            .rgb
            .get(px.x.round() as usize, px.y.round() as usize)
            .unwrap();
        for k in 0..3 {
            assert!(
                (got[k] as i32 - want[k]).abs() <= 40,
                "({x}, {y}): {got:?} vs {want:?}"
            );
        }
    }
}
