//! The low-level vision server component (`llvs`): the simulated HRP-2 stands in the
//! furnished room, the LLVS renders its stereo pair from the robot's state, detects the
//! pink ball in 3-D and logs images for Foxglove; bad configurations and scenes without a
//! ball give clear errors or explicit not-found messages.

use std::collections::BTreeMap;
use std::path::Path;

use runtime::InProcess;
use runtime::components::build_component;
use runtime::msg::{
    BallDetection, CameraCalibration, CameraImage, DepthSummary, ImageAnnotations, PointCloud,
    RobotState, numeric_type, points_type,
};

fn table(s: &str) -> toml::Value {
    toml::Value::Table(toml::from_str(s).unwrap())
}

const FURNISHED: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../scenes/furnished_room.toml"
);
const EMPTY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenes/empty_room.toml");

/// Small images (160 x 120 and 80 x 60 wide) keep the debug-profile test short.
fn llvs_cfg(scene: &str, extra: &str) -> String {
    format!(
        "scene = {scene:?}\nimage_scale = 0.25\nwide = \"wide\"\ndisparity_rate_hz = 5.0\n\
         max_disparity = 32\nlog_images_hz = 10.0\n{extra}"
    )
}

fn scheduler(scene: &str, llvs: &str) -> InProcess {
    let mut s = InProcess::new("hrp2");
    let robot = format!("[backend]\nscene = {scene:?}\n");
    s.add(build_component("sim-robot", table(&robot)).unwrap())
        .unwrap();
    s.add(build_component("llvs", table(llvs)).unwrap())
        .unwrap();
    s
}

fn ball_position(scene: &str) -> [f64; 3] {
    let sc = sim::Scene::from_file(scene).unwrap();
    sc.spheres
        .iter()
        .find(|s| s.name == "pink_ball")
        .unwrap()
        .position
}

#[test]
fn llvs_sees_the_ball_and_logs_images_for_foxglove() {
    let dir = std::env::temp_dir().join(format!("wv-llvs-{}", std::process::id()));
    let mcap_path = dir.join("llvs.mcap");
    let mut s = scheduler(
        FURNISHED,
        &llvs_cfg(FURNISHED, "truth_sphere = \"pink_ball\"\n"),
    );
    s.record_to(&mcap_path).unwrap();
    s.run_until(500_000_000, u64::MAX, |_| {}).unwrap();
    let summary = s.summary("llvs").unwrap();
    s.stop().unwrap();
    eprintln!("{summary}");

    // 30 Hz for 0.5 s: captures at 0, 33, 67, ... 467 ms.
    assert_eq!(summary["frames_processed"], 15, "{summary}");
    assert_eq!(summary["image_size"], serde_json::json!([160, 120]));
    let rate = summary["detection_rate"].as_f64().unwrap();
    assert!(rate >= 0.99, "detection rate {rate}: {summary}");
    let err = &summary["ball_error_m"];
    assert!(err["max"].as_f64().unwrap() < 0.05, "{summary}");

    // Read the log back: channels, schemas, counts, time stamps.
    let bytes = std::fs::read(&mcap_path).unwrap();
    let mut per_topic: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    let mut schemas: BTreeMap<String, (String, String, String)> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let sc = m.channel.schema.as_ref().unwrap();
        schemas.insert(
            m.channel.topic.clone(),
            (
                sc.name.clone(),
                sc.encoding.clone(),
                m.channel.message_encoding.clone(),
            ),
        );
        per_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.into_owned()));
    }
    let schema = |t: &str| schemas[&format!("walkvision/hrp2/{t}")].clone();
    let json = |s: &str| (s.to_string(), "jsonschema".to_string(), "json".to_string());
    assert_eq!(schema("ball"), json("walkvision.BallDetection"));
    assert_eq!(schema("depth"), json("walkvision.DepthSummary"));
    for cam in ["left", "right", "wide"] {
        assert_eq!(schema(&format!("image_{cam}")), json("foxglove.RawImage"));
        assert_eq!(
            schema(&format!("calibration_{cam}")),
            json("foxglove.CameraCalibration")
        );
    }
    for cam in ["left", "right"] {
        assert_eq!(
            schema(&format!("annotations_{cam}")),
            json("foxglove.ImageAnnotations")
        );
    }
    assert_eq!(schema("cloud"), json("foxglove.PointCloud"));
    let msgs = |t: &str| per_topic[&format!("walkvision/hrp2/{t}")].clone();

    // Every ball message: capture time = the stamp of a robot state = its log time here
    // (the robot ticks first at the same instant); the 3-D position near the truth.
    let states: Vec<u64> = msgs("state")
        .iter()
        .map(|(_, d)| {
            serde_json::from_slice::<RobotState>(d)
                .unwrap()
                .header
                .stamp_ns
        })
        .collect();
    let balls: Vec<BallDetection> = msgs("ball")
        .iter()
        .map(|(t, d)| {
            let b: BallDetection = serde_json::from_slice(d).unwrap();
            assert_eq!(b.header.stamp_ns, *t);
            b
        })
        .collect();
    assert_eq!(balls.len(), 15);
    let truth = ball_position(FURNISHED);
    for (k, b) in balls.iter().enumerate() {
        let expected = (k as f64 * 1e9 / 30.0).round() as u64;
        // first tick at or after k / 30 s, on the 1 ms grid
        assert_eq!(b.capture_ns, expected.div_ceil(1_000_000) * 1_000_000);
        assert!(states.binary_search(&b.capture_ns).is_ok());
        assert!(b.found, "{b:?}");
        assert_eq!(b.camera, "left");
        let e: f64 = (0..3)
            .map(|i| (b.position_world[i] - truth[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(e < 0.05, "frame {k}: world error {e} m: {b:?}");
        assert!(b.covariance[0] > 0.0 && b.covariance[8] > 0.0);
        assert!(b.position[2] > 1.0 && b.position[2] < 2.0, "{b:?}");
    }

    // Images at 10 Hz (0, 100, ..., 400 ms), stamped with the capture time, full size.
    for cam in ["left", "right", "wide"] {
        let imgs = msgs(&format!("image_{cam}"));
        assert_eq!(imgs.len(), 5, "{cam}");
        let cals = msgs(&format!("calibration_{cam}"));
        assert_eq!(cals.len(), 5, "{cam}");
        for ((t, d), (_, c)) in imgs.iter().zip(&cals) {
            let im: CameraImage = serde_json::from_slice(d).unwrap();
            assert_eq!(im.timestamp.to_ns(), *t);
            assert_eq!(im.frame_id, cam);
            assert_eq!(im.encoding, "rgb8");
            let (w, h) = if cam == "wide" { (80, 60) } else { (160, 120) };
            assert_eq!((im.width, im.height, im.step), (w, h, 3 * w));
            assert_eq!(im.data.len(), (3 * w * h) as usize);
            assert!(im.data.iter().any(|&x| x > 0), "{cam}: black image");
            let cal: CameraCalibration = serde_json::from_slice(c).unwrap();
            assert_eq!(cal.timestamp, im.timestamp);
            assert_eq!((cal.width, cal.height), (w, h));
            assert_eq!(cal.distortion_model, "plumb_bob");
        }
    }
    // The right calibration carries the baseline in P (Tx = -fx B).
    let cal: CameraCalibration = serde_json::from_slice(&msgs("calibration_right")[0].1).unwrap();
    assert!(cal.p[3] < 0.0, "{:?}", cal.p);
    // The raw JSON: data is a base64 string (Foxglove's JSON encoding of bytes).
    let raw: serde_json::Value = serde_json::from_slice(&msgs("image_left")[0].1).unwrap();
    assert!(raw["data"].is_string());
    assert!(raw["timestamp"]["sec"].is_u64() && raw["timestamp"]["nsec"].is_u64());

    // The ball drawn on each logged left and right image: same time stamps as the images,
    // the circle and the sphere centre where the detection of that capture put them
    // (Foxglove's image coordinates: pixel centres at + 0.5), in the image.
    let cal_l: CameraCalibration = serde_json::from_slice(&msgs("calibration_left")[0].1).unwrap();
    let by_capture = |ns: u64| balls.iter().find(|b| b.capture_ns == ns).unwrap();
    for cam in ["left", "right"] {
        let anns = msgs(&format!("annotations_{cam}"));
        let imgs = msgs(&format!("image_{cam}"));
        assert_eq!(anns.len(), imgs.len(), "{cam}");
        for ((t, a), (ti, i)) in anns.iter().zip(&imgs) {
            assert_eq!(t, ti);
            let im: CameraImage = serde_json::from_slice(i).unwrap();
            let a: ImageAnnotations = serde_json::from_slice(a).unwrap();
            let b = by_capture(im.timestamp.to_ns());
            assert_eq!(a.circles.len(), 1, "{cam}: {a:?}");
            assert_eq!(a.points.len(), 1);
            assert_eq!(a.texts.len(), 1);
            let c = &a.circles[0];
            let p = &a.points[0];
            assert_eq!(c.timestamp, im.timestamp);
            assert_eq!(p.timestamp, im.timestamp);
            assert_eq!(a.texts[0].timestamp, im.timestamp);
            assert_eq!(p.kind, points_type::POINTS);
            assert_eq!(p.points.len(), 1);
            let centre = p.points[0].to_pixel();
            if cam == "left" {
                // Exactly the published detection.
                assert!(
                    (centre[0] - b.pixel[0]).abs() < 1e-9 && (centre[1] - b.pixel[1]).abs() < 1e-9,
                    "{a:?} vs {b:?}"
                );
                assert!((c.diameter - 2.0 * b.radius_px).abs() < 1e-12);
                // And the projection of its 3-D position through the calibration.
                let k = &cal_l.k;
                let u = k[0] * b.position[0] / b.position[2] + k[2];
                let v = k[4] * b.position[1] / b.position[2] + k[5];
                // The detector's pixel is the blob's image centre; the sphere centre's
                // projection lies within a fraction of a pixel of it.
                assert!(
                    (u - centre[0]).abs() < 0.5 && (v - centre[1]).abs() < 0.5,
                    "projection ({u}, {v}) vs annotation {centre:?}"
                );
            } else {
                // The right image: shifted by the disparity along the row.
                assert!((centre[0] - (b.pixel[0] - b.disparity)).abs() < 1e-9);
                assert!((centre[1] - b.pixel[1]).abs() < 1.0, "{centre:?} vs {b:?}");
            }
            // The circle around the centre, inside the image.
            let cc = c.position.to_pixel();
            let r = 0.5 * c.diameter;
            assert!(r > 1.0 && (cc[0] - centre[0]).hypot(cc[1] - centre[1]) < r);
            assert!(cc[0] > 0.0 && cc[0] < f64::from(im.width));
            assert!(cc[1] > 0.0 && cc[1] < f64::from(im.height));
            assert!(a.texts[0].text.starts_with("ball z = "), "{a:?}");
        }
    }

    // Disparity at 5 Hz: 0, 200, 400 ms, with the same points as a Foxglove cloud.
    let depths = msgs("depth");
    let clouds = msgs("cloud");
    assert_eq!(depths.len(), 3);
    assert_eq!(clouds.len(), 3);
    for ((t, d), (tc, c)) in depths.iter().zip(&clouds) {
        assert_eq!(t, tc);
        let m: DepthSummary = serde_json::from_slice(d).unwrap();
        let pc: PointCloud = serde_json::from_slice(c).unwrap();
        assert_eq!(pc.timestamp.to_ns(), m.capture_ns);
        assert_eq!(pc.frame_id, "left");
        assert_eq!(pc.point_stride, 16);
        let names: Vec<(&str, u32, u8)> = pc
            .fields
            .iter()
            .map(|f| (f.name.as_str(), f.offset, f.kind))
            .collect();
        assert_eq!(
            names[..3],
            [
                ("x", 0, numeric_type::FLOAT32),
                ("y", 4, numeric_type::FLOAT32),
                ("z", 8, numeric_type::FLOAT32)
            ]
        );
        assert_eq!(names[3], ("red", 12, numeric_type::UINT8));
        assert_eq!(pc.data.len(), 16 * m.cloud.len());
        for (p, q) in pc.data.chunks(16).zip(&m.cloud) {
            let f = |k: usize| f32::from_le_bytes(p[4 * k..4 * k + 4].try_into().unwrap());
            assert_eq!([f(0), f(1), f(2)], *q);
            assert_eq!(p[15], 255);
        }
        assert!(pc.data.chunks(16).any(|p| p[12..15] != [0, 0, 0]));
        assert_eq!(m.capture_ns, *t);
        assert_eq!((m.width, m.height), (160, 120));
        assert!(m.valid_fraction > 0.3, "{}", m.valid_fraction);
        assert!(m.depth_min > 0.0 && m.depth_min <= m.depth_median);
        assert!(m.depth_median <= m.depth_max && m.depth_median < 10.0);
        assert!(!m.cloud.is_empty() && m.cloud.len() <= 20 * 15);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn llvs_reports_an_explicit_not_found_without_a_ball_or_a_state() {
    // A scene with cameras but no ball: every pair processed, none found, reason given.
    let mut s = scheduler(EMPTY, &llvs_cfg(EMPTY, ""));
    s.run_until(200_000_000, u64::MAX, |_| {}).unwrap();
    let summary = s.summary("llvs").unwrap();
    assert_eq!(summary["frames_processed"], 6, "{summary}");
    assert_eq!(summary["balls_found"], 0, "{summary}");
    assert_eq!(summary["not_found"]["no_blob"], 6, "{summary}");
    let b = s.io("llvs").unwrap().outbox.ball.msg();
    assert!(!b.found);
    assert_eq!(b.reason, "no_blob");

    // No robot: nothing to render from, an explicit not-found per capture.
    let mut s = InProcess::new("hrp2");
    s.add(build_component("llvs", table(&llvs_cfg(FURNISHED, ""))).unwrap())
        .unwrap();
    s.run_until(100_000_000, u64::MAX, |_| {}).unwrap();
    let summary = s.summary("llvs").unwrap();
    assert_eq!(summary["frames_processed"], 0, "{summary}");
    assert_eq!(summary["not_found"]["no_robot_state"], 3, "{summary}");
    assert_eq!(
        s.io("llvs").unwrap().outbox.ball.msg().reason,
        "no_robot_state"
    );
}

fn config_error(cfg: &str) -> String {
    match build_component("llvs", table(cfg)) {
        Ok(_) => panic!("accepted: {cfg}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn llvs_rejects_bad_configurations_with_clear_errors() {
    let base = format!("scene = {FURNISHED:?}\nimage_scale = 0.25\n");
    let e = config_error(&format!("{base}left = \"camera_top\"\n"));
    assert!(
        e.contains("camera_top") && e.contains("left, right, wide"),
        "{e}"
    );
    let e = config_error(&format!("{base}wide = \"fisheye\"\n"));
    assert!(e.contains("fisheye"), "{e}");
    for bad in ["0.0", "-30.0", "nan", "inf"] {
        let e = config_error(&format!("{base}rate_hz = {bad}\n"));
        assert!(e.contains("rate_hz"), "{bad}: {e}");
    }
    let e = config_error(&format!("{base}disparity_rate_hz = 0.0\n"));
    assert!(e.contains("disparity_rate_hz"), "{e}");
    let e = config_error(&format!("{base}log_images_hz = nan\n"));
    assert!(e.contains("log_images_hz"), "{e}");
    let e = config_error(&format!("{base}rate_hz = 2000.0\n"));
    assert!(e.contains("rate_hz"), "{e}");
    let e = config_error(&format!("scene = {FURNISHED:?}\nimage_scale = 0.0\n"));
    assert!(e.contains("image_scale"), "{e}");
    let e = config_error(&format!("{base}truth_sphere = \"moon\"\n"));
    assert!(e.contains("moon"), "{e}");
    let e = config_error(&format!("{base}[ball]\ncolor = \"ultraviolet\"\n"));
    assert!(e.contains("ultraviolet"), "{e}");
    let e = config_error(&format!("{base}left = \"right\"\n"));
    assert!(e.contains("same camera"), "{e}");
    let e = config_error(&format!("{base}frame_rate = 30.0\n"));
    assert!(e.contains("frame_rate"), "{e}");
    let missing = Path::new(FURNISHED).with_file_name("no_such_scene.toml");
    let e = config_error(&format!("scene = {:?}\n", missing.display().to_string()));
    assert!(e.contains("no_such_scene.toml"), "{e}");
}

/// A free pink ball thrown across the view is drawn, and detected, where it is at each
/// capture (the robot state carries the free objects' poses): the 3-D error against its
/// current pose stays small while it travels 0.4 m sideways and 0.2 m up and down (drawn
/// at its initial pose, the error would grow to 0.4 m).
#[test]
fn llvs_sees_a_moving_ball_where_it_is() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let text = std::fs::read_to_string(EMPTY)
        .unwrap()
        .replace("\"../robots/", &format!("\"{root}/robots/"));
    let scene = format!(
        "{text}\n[[object]]\nname = \"thrown_ball\"\nshape = {{ type = \"sphere\", radius = 0.1 }}\n\
         mass = 0.5\nposition = [1.5, -0.2, 0.82]\nvelocity = [0.0, 1.0, 2.0]\n\
         appearance = {{ color = [1.00, 0.41, 0.71, 1.0], texture = \"plain\", texture_seed = 0 }}\n"
    );
    let dir = std::env::temp_dir().join(format!("wv-llvs-moving-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("thrown_ball.toml");
    std::fs::write(&path, scene).unwrap();
    let path = path.display().to_string();
    let cfg = format!("scene = {path:?}\nimage_scale = 0.5\ntruth_sphere = \"thrown_ball\"\n");
    let mut s = scheduler(&path, &cfg);
    // 0.4 s of flight: y from -0.2 to 0.2 m, z up to 1.02 m and back to 0.82 m.
    s.run_until(400_000_000, u64::MAX, |_| {}).unwrap();
    let summary = s.summary("llvs").unwrap();
    s.stop().unwrap();
    std::fs::remove_dir_all(&dir).ok();
    eprintln!("{summary}");
    assert!(
        summary["frames_processed"].as_u64().unwrap() >= 12,
        "{summary}"
    );
    let rate = summary["detection_rate"].as_f64().unwrap();
    assert!(rate >= 0.9, "detection rate {rate}: {summary}");
    let max = summary["ball_error_m"]["max"].as_f64().unwrap();
    assert!(
        max < 0.03,
        "3-D error against the moving ball {max} m: {summary}"
    );
}
