//! `walkvision vision ...` on synthetic pairs written to a temporary directory.

use std::path::{Path, PathBuf};
use std::process::Command;

use camera::formats::{decode_pfm, encode_pfm, encode_png_gray, encode_png_rgb};
use vision::synthetic::{Rig, ball_case, textured_scene};

fn exe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_walkvision"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wv-vision-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn small_rig() -> Rig {
    Rig {
        width: 320,
        height: 240,
        f: 250.0,
        cx: 159.5,
        cy: 119.5,
        baseline: 0.12,
    }
}

fn calib_txt(rig: &Rig) -> String {
    format!(
        "cam0=[{f} 0 {cx}; 0 {f} {cy}; 0 0 1]\ncam1=[{f} 0 {cx}; 0 {f} {cy}; 0 0 1]\ndoffs=0\nbaseline={b}\nwidth={w}\nheight={h}\nndisp=64\nvmin=5\nvmax=60\n",
        f = rig.f,
        cx = rig.cx,
        cy = rig.cy,
        b = rig.baseline * 1000.0,
        w = rig.width,
        h = rig.height
    )
}

fn run(c: &mut Command) -> (bool, String, String) {
    let o = c.output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn p(d: &Path, f: &str) -> PathBuf {
    d.join(f)
}

#[test]
fn disparity_of_a_middlebury_layout_pair_with_ground_truth() {
    let rig = small_rig();
    let d = tmp("disp");
    let pair = textured_scene(2).render_pair(&rig);
    std::fs::write(p(&d, "im0.png"), encode_png_rgb(&pair.left.rgb).unwrap()).unwrap();
    std::fs::write(p(&d, "im1.png"), encode_png_rgb(&pair.right.rgb).unwrap()).unwrap();
    std::fs::write(p(&d, "disp0GT.pfm"), encode_pfm(&pair.disparity)).unwrap();
    std::fs::write(
        p(&d, "mask0nocc.png"),
        encode_png_gray(&pair.nonoccluded).unwrap(),
    )
    .unwrap();
    std::fs::write(p(&d, "calib.txt"), calib_txt(&rig)).unwrap();
    let out = d.join("out");
    let (ok, stdout, stderr) = run(exe()
        .args(["vision", "disparity"])
        .arg(p(&d, "im0.png"))
        .arg(p(&d, "im1.png"))
        .arg("--calib")
        .arg(p(&d, "calib.txt"))
        .arg("--gt")
        .arg(p(&d, "disp0GT.pfm"))
        .arg("--mask")
        .arg(p(&d, "mask0nocc.png"))
        .arg("--out")
        .arg(&out));
    assert!(ok, "{stderr}");
    assert!(stdout.contains("bad-2px (non-occluded"), "{stdout}");
    for f in [
        "disparity.pfm",
        "disparity.png",
        "depth.png",
        "depth_mm.png",
        "cloud.ply",
        "disparity.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let disp = decode_pfm(&std::fs::read(out.join("disparity.pfm")).unwrap()).unwrap();
    assert_eq!(disp.dims(), (rig.width, rig.height));
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("disparity.json")).unwrap()).unwrap();
    let bad = rep["bad2_nonoccluded"].as_f64().unwrap();
    assert!(bad < 10.0, "bad-2px {bad} %");
    // Mismatched images: a clear error, no panic.
    let small = camera::RgbImage::new(100, 80, [0; 3]);
    std::fs::write(p(&d, "small.png"), encode_png_rgb(&small).unwrap()).unwrap();
    let (ok, _, stderr) = run(exe()
        .args(["vision", "disparity"])
        .arg(p(&d, "im0.png"))
        .arg(p(&d, "small.png"))
        .args(["--max-disp", "64", "--out"])
        .arg(&out));
    assert!(
        !ok && stderr.contains("100x80") && !stderr.contains("panicked"),
        "{stderr}"
    );
    // Unreadable image and missing calibration.
    std::fs::write(p(&d, "junk.png"), b"not a png").unwrap();
    let (ok, _, stderr) = run(exe()
        .args(["vision", "disparity"])
        .arg(p(&d, "junk.png"))
        .arg(p(&d, "im1.png"))
        .args(["--max-disp", "64", "--out"])
        .arg(&out));
    assert!(
        !ok && stderr.contains("junk.png") && !stderr.contains("panicked"),
        "{stderr}"
    );
    let (ok, _, stderr) = run(exe()
        .args(["vision", "disparity"])
        .arg(p(&d, "im0.png"))
        .arg(p(&d, "im1.png"))
        .arg("--calib")
        .arg(p(&d, "nowhere.txt"))
        .args(["--max-disp", "64", "--out"])
        .arg(&out));
    assert!(
        !ok && stderr.contains("nowhere.txt") && !stderr.contains("panicked"),
        "{stderr}"
    );
}

#[test]
fn edges_and_detect_write_their_outputs() {
    let rig = Rig::vga();
    let d = tmp("detect");
    let case = ball_case(5, 0, &rig);
    let pair = case.scene.render_pair(&rig);
    std::fs::write(p(&d, "l.png"), encode_png_rgb(&pair.left.rgb).unwrap()).unwrap();
    std::fs::write(p(&d, "r.png"), encode_png_rgb(&pair.right.rgb).unwrap()).unwrap();
    let mut c = calib_txt(&rig);
    c = c.replace("ndisp=64", "ndisp=128");
    std::fs::write(p(&d, "calib.txt"), c).unwrap();
    let out = d.join("edges");
    let (ok, _, stderr) = run(exe()
        .args(["vision", "edges"])
        .arg(p(&d, "l.png"))
        .arg("--out")
        .arg(&out));
    assert!(ok, "{stderr}");
    assert!(out.join("sobel.png").exists() && out.join("canny.png").exists());
    let out = d.join("det");
    let (ok, _, stderr) = run(exe()
        .args(["vision", "detect"])
        .arg(p(&d, "l.png"))
        .arg("--right")
        .arg(p(&d, "r.png"))
        .arg("--calib")
        .arg(p(&d, "calib.txt"))
        .args(["--color", "pink", "--out"])
        .arg(&out));
    assert!(ok, "{stderr}");
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("blobs.json")).unwrap()).unwrap();
    assert_eq!(rep["found"], true, "{rep}");
    let pos: Vec<f64> = rep["position_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let err: f64 = (0..3)
        .map(|i| (pos[i] - case.centre[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err < 0.05, "error {err} m");
    assert!(out.join("detect.png").exists());
    // A ball-free pair: found = false, exit code 0.
    let empty = textured_scene(1).render_pair(&rig);
    std::fs::write(p(&d, "el.png"), encode_png_rgb(&empty.left.rgb).unwrap()).unwrap();
    std::fs::write(p(&d, "er.png"), encode_png_rgb(&empty.right.rgb).unwrap()).unwrap();
    let (ok, _, stderr) = run(exe()
        .args(["vision", "detect"])
        .arg(p(&d, "el.png"))
        .arg("--right")
        .arg(p(&d, "er.png"))
        .arg("--calib")
        .arg(p(&d, "calib.txt"))
        .args(["--out"])
        .arg(&out));
    assert!(ok, "{stderr}");
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("blobs.json")).unwrap()).unwrap();
    assert_eq!(rep["found"], false, "{rep}");
    // --right without --calib, unknown colour: errors.
    let (ok, _, stderr) = run(exe()
        .args(["vision", "detect"])
        .arg(p(&d, "l.png"))
        .arg("--right")
        .arg(p(&d, "r.png"))
        .arg("--out")
        .arg(&out));
    assert!(!ok && stderr.contains("--calib"), "{stderr}");
    let (ok, _, stderr) = run(exe()
        .args(["vision", "detect"])
        .arg(p(&d, "l.png"))
        .args(["--color", "mauve", "--out"])
        .arg(&out));
    assert!(!ok && stderr.contains("mauve"), "{stderr}");
}
