//! `walkvision run scenarios/look_at_ball.toml`: the scenario as shipped, shortened to
//! 0.5 s with 160 x 120 images (the debug build is slow), writes the MCAP log with the
//! images and a summary whose LLVS figures say the ball was seen where it is.

use std::path::PathBuf;
use std::process::Command;

#[test]
fn look_at_ball_runs_and_reports_detections() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let text = std::fs::read_to_string(root.join("scenarios/look_at_ball.toml")).unwrap();
    let short = text
        .replacen("duration_s = 2.0", "duration_s = 0.5", 1)
        .replacen("image_scale = 1.0", "image_scale = 0.25", 1)
        .replacen("max_disparity = 64", "max_disparity = 32", 1);
    assert_ne!(short, text);
    let scene = root.join("scenes/furnished_room.toml");
    let short = short.replace(
        "\"../scenes/furnished_room.toml\"",
        &format!("{:?}", scene.display().to_string()),
    );
    let dir = std::env::temp_dir().join(format!("wv-look-at-ball-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("look_at_ball.toml");
    std::fs::write(&scenario, short).unwrap();
    let out_dir = dir.join("out");
    let out = Command::new(env!("CARGO_BIN_EXE_walkvision"))
        .current_dir(&root)
        .arg("run")
        .arg(&scenario)
        .arg("--out")
        .arg(&out_dir)
        .arg("--quiet")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("llvs: 15 stereo pairs (160x120) processed"),
        "{stdout}"
    );
    assert!(
        stdout.contains("3-D error against the scene's ball"),
        "{stdout}"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let llvs = s["components"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c[0] == "llvs")
        .map(|c| c[1].clone())
        .unwrap();
    assert_eq!(llvs["frames_processed"], 15, "{llvs}");
    assert!(llvs["detection_rate"].as_f64().unwrap() >= 0.99, "{llvs}");
    assert!(
        llvs["ball_error_m"]["max"].as_f64().unwrap() < 0.05,
        "{llvs}"
    );
    assert!(llvs["render_ms"]["mean"].as_f64().unwrap() > 0.0, "{llvs}");
    let count = |t: &str| {
        s["messages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m[0] == t)
            .and_then(|m| m[1].as_u64())
            .unwrap_or(0)
    };
    assert_eq!(count("ball"), 15);
    assert_eq!(count("image_left"), 5);
    assert_eq!(count("image_wide"), 5);
    assert_eq!(count("depth"), 3);
    assert_eq!(count("annotations_left"), 5);
    assert_eq!(count("annotations_right"), 5);
    assert_eq!(count("cloud"), 3);
    let mcap = std::fs::metadata(out_dir.join("look_at_ball.mcap")).unwrap();
    // 15 pairs' worth of base64 images: well over the 3 x 5 x 57.6 kB of pixels
    assert!(mcap.len() > 15 * 57_600, "{}", mcap.len());
    std::fs::remove_dir_all(&dir).unwrap();
}
