//! Write synthetic stereo pairs with exact ground truth (the OpenCV cross-check's input):
//! `cargo run --release -p walkvision-vision --example synth_pairs -- OUT_DIR [N [NOISE]]`
//! (`NOISE`: pixel noise in grey levels, default the scene's 1) writes
//! `OUT_DIR/pairNN/{im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt}` in the
//! Middlebury 2014 layout (640x480, f = 500 px, B = 0.12 m), and prints this crate's SGM
//! bad-2px on each.

use camera::Image;
use camera::formats::{encode_pfm, encode_png_gray, encode_png_rgb};
use std::path::PathBuf;
use vision::sgm::{Sgm, SgmParams};
use vision::synthetic::{Rig, textured_scene};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "out/synth_pairs".into()));
    let n: u32 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(4);
    // Optional third argument: the pixel noise (grey levels; default the scene's, 1).
    let noise: Option<f64> = args.next().map(|s| s.parse()).transpose()?;
    let rig = Rig::vga();
    let mut sgm = Sgm::new(SgmParams::default(), rig.width, rig.height)?;
    let mut disp = Image::new(rig.width, rig.height, 0.0f32);
    for k in 0..n {
        let mut scene = textured_scene(k);
        if let Some(noise) = noise {
            scene.noise = noise;
        }
        let pair = scene.render_pair(&rig);
        let dir = out.join(format!("pair{k:02}"));
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join("im0.png"), encode_png_rgb(&pair.left.rgb)?)?;
        std::fs::write(dir.join("im1.png"), encode_png_rgb(&pair.right.rgb)?)?;
        std::fs::write(dir.join("disp0GT.pfm"), encode_pfm(&pair.disparity))?;
        std::fs::write(
            dir.join("mask0nocc.png"),
            encode_png_gray(&pair.nonoccluded)?,
        )?;
        std::fs::write(
            dir.join("calib.txt"),
            format!(
                "cam0=[{f} 0 {cx}; 0 {f} {cy}; 0 0 1]\ncam1=[{f} 0 {cx}; 0 {f} {cy}; 0 0 1]\ndoffs=0\nbaseline={b}\nwidth={w}\nheight={h}\nndisp=128\nvmin=10\nvmax=110\n",
                f = rig.f,
                cx = rig.cx,
                cy = rig.cy,
                b = rig.baseline * 1000.0,
                w = rig.width,
                h = rig.height
            ),
        )?;
        sgm.compute(
            &pair.left.rgb.to_gray(),
            &pair.right.rgb.to_gray(),
            &mut disp,
        )?;
        let (mut n, mut bad, mut inv) = (0, 0, 0);
        for ((&d, &g), &m) in disp
            .data()
            .iter()
            .zip(pair.disparity.data())
            .zip(pair.nonoccluded.data())
        {
            if m == 255 && g.is_finite() {
                n += 1;
                if !d.is_finite() {
                    inv += 1;
                    bad += 1;
                } else if (d - g).abs() > 2.0 {
                    bad += 1;
                }
            }
        }
        std::fs::write(dir.join("disp0_ours.pfm"), encode_pfm(&disp))?;
        println!(
            "{}: bad-2px {:.2} % ({:.2} % invalid) of {n} non-occluded pixels",
            dir.display(),
            100.0 * f64::from(bad) / f64::from(n),
            100.0 * f64::from(inv) / f64::from(n)
        );
    }
    Ok(())
}
