//! A map built from analytically ray-cast depth images of a known box room agrees with the
//! room's geometry; the `.bt` round trip; determinism; dense and hashed deduplication agree.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use world::{
    DEFAULT_MAX_READ_VOXELS, DepthImage, Frustum, InsertOptions, InsertStats, Inserter, MapParams,
    Occupancy, OccupancyMap, PinholeIntrinsics, grid_png, read_bt, write_bt,
};

/// An axis-aligned box `[lo, hi]`.
#[derive(Clone, Copy)]
struct Aabb {
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

/// A room (inside of `room`) with box obstacles.
struct Scene {
    room: Aabb,
    boxes: Vec<Aabb>,
}

impl Scene {
    fn new() -> Self {
        Self {
            room: Aabb {
                lo: Vector3::new(0.0, 0.0, 0.0),
                hi: Vector3::new(6.0, 5.0, 3.0),
            },
            boxes: vec![
                Aabb {
                    lo: Vector3::new(4.2, 2.2, 0.0),
                    hi: Vector3::new(4.8, 2.8, 0.8),
                },
                Aabb {
                    lo: Vector3::new(1.0, 3.6, 0.0),
                    hi: Vector3::new(1.4, 4.4, 1.6),
                },
            ],
        }
    }

    /// Distance along the unit ray `o + t d` to the first surface.
    fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        // Exit of the room's inside.
        let mut t_best = f64::INFINITY;
        for a in 0..3 {
            if d[a] > 0.0 {
                t_best = t_best.min((self.room.hi[a] - o[a]) / d[a]);
            } else if d[a] < 0.0 {
                t_best = t_best.min((self.room.lo[a] - o[a]) / d[a]);
            }
        }
        for b in &self.boxes {
            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
            for a in 0..3 {
                if d[a].abs() < 1e-15 {
                    if o[a] < b.lo[a] || o[a] > b.hi[a] {
                        t0 = f64::INFINITY;
                    }
                } else {
                    let (s0, s1) = ((b.lo[a] - o[a]) / d[a], (b.hi[a] - o[a]) / d[a]);
                    t0 = t0.max(s0.min(s1));
                    t1 = t1.min(s0.max(s1));
                }
            }
            if t0 <= t1 && t0 < t_best {
                t_best = t0;
            }
        }
        t_best
    }

    /// Distance from a point to the nearest surface (room walls or box faces).
    fn surface_distance(&self, p: &Vector3<f64>) -> f64 {
        let mut d = f64::INFINITY;
        for a in 0..3 {
            d = d.min((p[a] - self.room.lo[a]).abs());
            d = d.min((p[a] - self.room.hi[a]).abs());
        }
        for b in &self.boxes {
            // Distance to the box's boundary.
            let mut out = 0.0f64;
            let mut inside = f64::INFINITY;
            for a in 0..3 {
                let e = (b.lo[a] - p[a]).max(p[a] - b.hi[a]);
                if e > 0.0 {
                    out += e * e;
                }
                inside = inside.min((p[a] - b.lo[a]).min(b.hi[a] - p[a]));
            }
            d = d.min(if out > 0.0 {
                out.sqrt()
            } else {
                inside.max(0.0)
            });
        }
        d
    }
}

const W: usize = 320;
const H: usize = 240;

fn intrinsics() -> PinholeIntrinsics {
    PinholeIntrinsics {
        fx: 262.5,
        fy: 262.5,
        cx: 159.5,
        cy: 119.5,
    }
}

/// Camera pose: at `pos`, yawed and pitched (down positive) body frame, optical axes.
fn camera_pose(pos: Vector3<f64>, yaw: f64, pitch: f64) -> Isometry3<f64> {
    let body = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch);
    // Optical x right = -y body, y down = -z body, z forward = x body.
    let optical = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let r = body.matrix() * optical;
    Isometry3::from_parts(pos.into(), UnitQuaternion::from_matrix(&r))
}

fn render(scene: &Scene, pose: &Isometry3<f64>) -> Vec<f32> {
    let k = intrinsics();
    let mut depth = vec![0.0f32; W * H];
    let o = pose.translation.vector;
    for v in 0..H {
        for u in 0..W {
            let ray_cam = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
            let dir = pose.rotation * ray_cam;
            let n = dir.norm();
            let t = scene.cast(&o, &(dir / n));
            // z depth = distance along the optical axis.
            depth[v * W + u] = (t / n) as f32;
        }
    }
    depth
}

fn poses() -> Vec<Isometry3<f64>> {
    let mut p = Vec::new();
    for i in 0..8 {
        for pitch in [0.35, -0.1] {
            p.push(camera_pose(
                Vector3::new(3.0, 2.5, 1.2),
                f64::from(i) * std::f64::consts::FRAC_PI_4,
                pitch,
            ));
        }
    }
    p
}

fn build(scene: &Scene, inserter: &mut Inserter, frames: usize) -> OccupancyMap {
    let mut map = OccupancyMap::new(MapParams::default()).unwrap();
    let opts = InsertOptions {
        max_range: Some(4.0),
    };
    for pose in poses().into_iter().take(frames) {
        let d = render(scene, &pose);
        let img = DepthImage::new(W, H, &d).unwrap();
        inserter
            .insert_depth(&mut map, &img, &intrinsics(), &pose, &opts)
            .unwrap();
    }
    map
}

/// Whether a surface point is seen by some camera within the max range.
fn visible(scene: &Scene, p: &Vector3<f64>, poses: &[Isometry3<f64>], max_range: f64) -> bool {
    let k = intrinsics();
    poses.iter().any(|pose| {
        let c = pose.inverse() * Point3::from(*p);
        if c.z <= 0.0 {
            return false;
        }
        let u = k.fx * c.x / c.z + k.cx;
        let v = k.fy * c.y / c.z + k.cy;
        if !(u >= 0.0 && u <= (W - 1) as f64 && v >= 0.0 && v <= (H - 1) as f64) {
            return false;
        }
        let o = pose.translation.vector;
        let dist = (p - o).norm();
        dist <= max_range && (scene.cast(&o, &((p - o) / dist)) - dist).abs() < 1e-6
    })
}

#[test]
fn map_of_a_rendered_room_agrees_with_its_geometry() {
    let scene = Scene::new();
    let map = build(&scene, &mut Inserter::new(), 16);
    let res = map.resolution();

    // Occupied voxels lie on surfaces.
    let occ = map.occupied_keys();
    assert!(occ.len() > 10_000, "{} occupied voxels", occ.len());
    let near = occ
        .iter()
        .filter(|k| scene.surface_distance(&map.center_of(**k).coords) <= res)
        .count();
    let precision = near as f64 / occ.len() as f64;

    // Visible surfaces are covered: sample every 5 cm on each face of the room and boxes.
    let poses = poses();
    let mut samples = Vec::new();
    let step = 0.05;
    let mut face = |a: usize, c: f64, lo: Vector3<f64>, hi: Vector3<f64>, normal: f64| {
        let (b, e) = ((a + 1) % 3, (a + 2) % 3);
        let nb = ((hi[b] - lo[b]) / step) as usize;
        let ne = ((hi[e] - lo[e]) / step) as usize;
        for i in 0..nb {
            for j in 0..ne {
                let mut p = Vector3::zeros();
                p[a] = c + normal * 1e-9;
                p[b] = lo[b] + (i as f64 + 0.5) * step;
                p[e] = lo[e] + (j as f64 + 0.5) * step;
                samples.push(p);
            }
        }
    };
    let r = scene.room;
    for a in 0..3 {
        face(a, r.lo[a], r.lo, r.hi, 1.0);
        face(a, r.hi[a], r.lo, r.hi, -1.0);
    }
    for b in &scene.boxes {
        for a in 0..3 {
            face(a, b.lo[a], b.lo, b.hi, -1.0);
            face(a, b.hi[a], b.lo, b.hi, 1.0);
        }
    }
    let mut seen = 0usize;
    let mut covered = 0usize;
    for p in samples.iter().filter(|p| visible(&scene, p, &poses, 3.9)) {
        seen += 1;
        let k = map.key_of(&Point3::from(*p)).unwrap();
        let hit = (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dz| {
                    map.state(world::VoxelKey::new(k.x + dx, k.y + dy, k.z + dz))
                        == Occupancy::Occupied
                })
            })
        });
        covered += usize::from(hit);
    }
    let recall = covered as f64 / seen as f64;
    println!(
        "occupied {}, within one voxel of a surface {:.2} %, visible surface samples {seen}, covered {:.2} %",
        occ.len(),
        100.0 * precision,
        100.0 * recall
    );
    assert!(seen > 5_000, "{seen} visible samples");
    assert!(precision >= 0.95, "precision {precision}");
    assert!(recall >= 0.95, "recall {recall}");

    // The camera's own position is free, a ray towards +x hits the x = 6 wall.
    let eye = Point3::new(3.0, 2.5, 1.2);
    assert_eq!(map.state_at(&eye), Occupancy::Free);
    let hit = map
        .cast_ray(&eye, &Vector3::new(1.0, 0.0, 0.0), 5.0, false)
        .unwrap()
        .unwrap();
    assert!((hit.center.x - 6.0).abs() <= res, "{hit:?}");
    // Towards the first obstacle's face at x = 4.2.
    let hit = map
        .cast_ray(
            &Point3::new(3.0, 2.5, 0.4),
            &Vector3::new(1.0, 0.0, 0.0),
            5.0,
            false,
        )
        .unwrap()
        .unwrap();
    assert!((hit.center.x - 4.2).abs() <= res, "{hit:?}");

    // The walking projection: the obstacles and walls are occupied, open floor free.
    let grid = map.project_2d(0.1, 1.5).unwrap();
    let at = |x: f64, y: f64| {
        let (i, j) = grid.cell_of(x, y).unwrap();
        grid.get(i, j)
    };
    // A surface at x = c lands in the voxel on either side of c (rounding of the hit point).
    let occupied_at_x = |x: f64, y: f64| {
        at(x - 0.01, y) == Occupancy::Occupied || at(x + 0.01, y) == Occupancy::Occupied
    };
    assert!(occupied_at_x(4.2, 2.5));
    assert!(occupied_at_x(1.4, 4.0));
    assert!(occupied_at_x(6.0, 1.0));
    assert_eq!(at(2.0, 1.5), Occupancy::Free);
    assert_eq!(at(3.5, 2.5), Occupancy::Free);
    // Behind the first obstacle (seen from the camera) the floor column is unknown or
    // occupied (the box), never free.
    assert_ne!(at(4.5, 2.5), Occupancy::Free);
    let png = grid_png(&grid).unwrap();
    let decoder = png::Decoder::new(std::io::Cursor::new(&png));
    let reader = decoder.read_info().unwrap();
    assert_eq!(
        (reader.info().width as usize, reader.info().height as usize),
        (grid.width, grid.height)
    );
}

#[test]
fn bt_round_trip_is_identical() {
    let scene = Scene::new();
    let map = build(&scene, &mut Inserter::new(), 16);
    let mut bytes = Vec::new();
    let stats = write_bt(&map, &mut bytes).unwrap();
    let back = read_bt(&bytes[..], DEFAULT_MAX_READ_VOXELS).unwrap();
    let mut ml = map.clone();
    ml.to_max_likelihood();
    assert!(
        back == ml,
        "read-back map differs from the written (max-likelihood) map"
    );
    assert_eq!(back.counts(), map.counts());
    let mut again = Vec::new();
    assert_eq!(write_bt(&back, &mut again).unwrap(), stats);
    assert!(again == bytes, "rewritten .bt differs");
    // Pruning happened: fewer leaves than known voxels.
    let c = map.counts();
    assert!(stats.leaves < c.free + c.occupied, "{stats:?} {c:?}");
}

#[test]
fn same_map_whatever_the_thread_count_and_the_dedup_set() {
    let scene = Scene::new();
    let run = |threads: usize, limit: Option<usize>| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut ins = match limit {
                Some(l) => Inserter::with_scratch_limit(l),
                None => Inserter::new(),
            };
            build(&scene, &mut ins, 3)
        })
    };
    let one = run(1, None);
    let three = run(3, None);
    assert!(one == three, "1 and 3 threads differ");
    let hashed = run(2, Some(0));
    assert!(one == hashed, "dense and hashed deduplication differ");
    let (mut a, mut b) = (Vec::new(), Vec::new());
    write_bt(&one, &mut a).unwrap();
    write_bt(&three, &mut b).unwrap();
    assert!(a == b);
}

/// A depth frame inserted into fresh maps by `near` and by `whole`: their stats and maps.
fn both_modes(
    near: &mut Inserter,
    whole: &mut Inserter,
    d: &[f32],
    pose: &Isometry3<f64>,
    opts: &InsertOptions,
) -> ((InsertStats, OccupancyMap), (InsertStats, OccupancyMap)) {
    let img = DepthImage::new(W, H, d).unwrap();
    let insert = |ins: &mut Inserter| {
        let mut m = OccupancyMap::new(MapParams::default()).unwrap();
        let s = ins
            .insert_depth(&mut m, &img, &intrinsics(), pose, opts)
            .unwrap();
        (s, m)
    };
    (insert(near), insert(whole))
}

/// The near field judged voxel by voxel gives the map of walking every ray whole, voxel for
/// voxel and log-odds for log-odds: depth frames from poses on the voxel grid (rays through
/// voxel edges and corners at 45 degrees) and off it, tilted, and the same rays as clouds.
#[test]
fn near_field_equals_walking_every_ray() {
    let scene = Scene::new();
    let opts = InsertOptions {
        max_range: Some(4.0),
    };
    let mut poses = poses();
    poses.push(camera_pose(Vector3::new(1.2345, 1.1111, 0.6789), 0.3, 0.6));
    poses.push(camera_pose(Vector3::new(4.5, 3.0, 2.0), 2.5, -0.4));
    let mut near = Inserter::new();
    let mut whole = Inserter::new();
    whole.set_near_field(false);
    let mut judged = 0;
    for (i, pose) in poses.iter().enumerate() {
        let d = render(&scene, pose);
        let ((sa, a), (sb, b)) = both_modes(&mut near, &mut whole, &d, pose, &opts);
        assert_eq!(sb.judged_voxels, 0);
        judged += sa.judged_voxels;
        assert_eq!(
            (sa.free_voxels, sa.occupied_voxels),
            (sb.free_voxels, sb.occupied_voxels),
            "pose {i}"
        );
        assert!(a == b, "pose {i}: maps differ");
        // The same rays as a cloud in the camera frame (a view derived from the rays).
        let cloud = cloud_of(&d);
        let mut a = OccupancyMap::new(MapParams::default()).unwrap();
        let mut b = OccupancyMap::new(MapParams::default()).unwrap();
        let sa = near.insert_points(&mut a, &cloud, pose, &opts).unwrap();
        whole.insert_points(&mut b, &cloud, pose, &opts).unwrap();
        judged += sa.judged_voxels;
        assert!(a == b, "pose {i}, cloud: maps differ");
    }
    assert!(
        judged > 100_000,
        "near field hardly used: {judged} voxels judged"
    );
    // Frames with holes (no reading: 0 and infinite depths, single pixels and patches) and
    // readings too near for the near field (walked whole, amid binned ones).
    for (i, pose) in poses.iter().enumerate().step_by(5) {
        let mut d = render(&scene, pose);
        for (j, z) in d.iter_mut().enumerate() {
            let (u, v) = (j % W, j / W);
            if (u * 7 + v * 13) % 29 == 0 || (100..140).contains(&u) && v < 200 {
                *z = 0.0;
            } else if (300..340).contains(&v) && (u / 16) % 3 == 0 {
                *z = f32::INFINITY;
            } else if (400..420).contains(&u) && (50..120).contains(&v) || (u + v) % 97 == 0 {
                *z = 0.03 + 0.001 * (u % 5) as f32;
            }
        }
        let ((sa, a), (_, b)) = both_modes(&mut near, &mut whole, &d, pose, &opts);
        assert!(
            sa.judged_voxels > 0 && sa.no_reading > 10_000,
            "pose {i}: {sa:?}"
        );
        assert!(a == b, "pose {i}, with holes: maps differ");
    }
}

/// A rendered depth image's readings as a cloud in the camera frame (z along the view).
fn cloud_of(d: &[f32]) -> Vec<Point3<f64>> {
    let k = intrinsics();
    d.iter()
        .enumerate()
        .map(|(j, &z)| {
            let (u, v, z) = ((j % W) as f64, (j / W) as f64, f64::from(z));
            Point3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z)
        })
        .collect()
}

/// The same from 30 pseudo-random poses in the room (positions, headings and pitches) and
/// ranges of 1 to 6 m (rays cut at the range among them), every third frame's rays as a
/// cloud too: the split of each ray between its walks and the voxel pass (which judges
/// every voxel beginning within the depths the rays skip) away from the grid-aligned poses.
#[test]
fn near_field_equals_walking_every_ray_from_random_poses() {
    let scene = Scene::new();
    let mut near = Inserter::new();
    let mut whole = Inserter::new();
    whole.set_near_field(false);
    // (A fixed linear congruential sequence: the same poses every run.)
    let mut state: u64 = 987_654_321;
    let mut rnd = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for i in 0..30 {
        let pos = Vector3::new(1.0 + 4.0 * rnd(), 1.0 + 3.0 * rnd(), 0.3 + 1.8 * rnd());
        let pose = camera_pose(pos, std::f64::consts::TAU * rnd(), -0.8 + 1.4 * rnd());
        let opts = InsertOptions {
            max_range: Some([4.0, 2.0, 1.0, 6.0, 3.0][i % 5]),
        };
        let d = render(&scene, &pose);
        let ((sa, a), (_, b)) = both_modes(&mut near, &mut whole, &d, &pose, &opts);
        assert!(a == b, "pose {i}: maps differ ({sa:?})");
        if i % 3 == 0 {
            let cloud = cloud_of(&d);
            let mut a = OccupancyMap::new(MapParams::default()).unwrap();
            let mut b = OccupancyMap::new(MapParams::default()).unwrap();
            near.insert_points(&mut a, &cloud, &pose, &opts).unwrap();
            whole.insert_points(&mut b, &cloud, &pose, &opts).unwrap();
            assert!(a == b, "pose {i}, cloud: maps differ");
        }
    }
}

/// The same with an image of odd width and height (a pyramid whose level 0 has a last row
/// and column without a pair): the rendered frames cropped by a row and a column.
#[test]
fn near_field_equals_walking_every_ray_in_odd_images() {
    let scene = Scene::new();
    let opts = InsertOptions {
        max_range: Some(4.0),
    };
    let (w, h) = (W - 1, H - 1);
    let mut near = Inserter::new();
    let mut whole = Inserter::new();
    whole.set_near_field(false);
    for (i, pose) in poses().iter().enumerate().step_by(3) {
        let d = render(&scene, pose);
        let crop: Vec<f32> = (0..h).flat_map(|v| d[v * W..][..w].to_vec()).collect();
        let img = DepthImage::new(w, h, &crop).unwrap();
        let insert = |ins: &mut Inserter| {
            let mut m = OccupancyMap::new(MapParams::default()).unwrap();
            let s = ins
                .insert_depth(&mut m, &img, &intrinsics(), pose, &opts)
                .unwrap();
            (s, m)
        };
        let ((sa, a), (_, b)) = (insert(&mut near), insert(&mut whole));
        assert!(sa.judged_voxels > 0, "pose {i}: {sa:?}");
        assert!(a == b, "pose {i}, odd image: maps differ");
    }
}

#[test]
fn frustum_query_separates_seen_and_unseen() {
    let scene = Scene::new();
    let pose = camera_pose(Vector3::new(3.0, 2.5, 1.2), 0.0, 0.0);
    let mut map = OccupancyMap::new(MapParams::with_resolution(0.05)).unwrap();
    let d = render(&scene, &pose);
    Inserter::new()
        .insert_depth(
            &mut map,
            &DepthImage::new(W, H, &d).unwrap(),
            &intrinsics(),
            &pose,
            &InsertOptions::default(),
        )
        .unwrap();
    let f = Frustum {
        intrinsics: intrinsics(),
        width: W,
        height: H,
        world_from_camera: pose,
        near: 0.2,
        far: 4.0,
    };
    let v = map.frustum_voxels(&f).unwrap();
    // Looking along +x at the x = 6 wall 3 m away (and the first box): the frustum up to 4 m
    // holds the wall, and what is unknown is beyond the surfaces.
    assert!(v.occupied.len() as f64 > 0.9 * map.counts().occupied as f64);
    let inv = pose.inverse();
    let behind = v
        .unknown
        .iter()
        .filter(|k| {
            let p = map.center_of(**k);
            let c = inv * p;
            let t = scene.cast(
                &pose.translation.vector,
                &(p.coords - pose.translation.vector).normalize(),
            );
            (p.coords - pose.translation.vector).norm() >= t - 0.1 || c.z < 0.25
        })
        .count();
    assert!(v.unknown.len() > 1000);
    assert!(
        behind as f64 >= 0.99 * v.unknown.len() as f64,
        "{behind} of {}",
        v.unknown.len()
    );
    assert!(v.free > 10_000);
}

#[test]
fn bad_depth_and_out_of_range_poses_are_refused() {
    let mut map = OccupancyMap::new(MapParams::default()).unwrap();
    let mut ins = Inserter::new();
    let d = vec![-1.0f32; 4];
    let e = ins
        .insert_depth(
            &mut map,
            &DepthImage::new(2, 2, &d).unwrap(),
            &intrinsics(),
            &Isometry3::identity(),
            &InsertOptions::default(),
        )
        .unwrap_err();
    assert!(e.to_string().contains("(0, 0)"), "{e}");
    let far = Isometry3::translation(1000.0, 0.0, 0.0);
    let e = ins
        .insert_points(
            &mut map,
            &[Point3::new(1.0, 0.0, 0.0)],
            &far,
            &InsertOptions::default(),
        )
        .unwrap_err();
    assert!(e.to_string().contains("outside"), "{e}");
    assert!(map.is_empty());
    assert!(matches!(
        map.project_2d(0.0, 1.0),
        Err(world::WorldError::EmptyMap)
    ));
}
