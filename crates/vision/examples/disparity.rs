//! The SGM of `walkvision vision disparity` without the rest of the binary (for quick
//! cross-checks): `disparity LEFT.png RIGHT.png --max-disp N --out DIR [--bands B]
//! [--repeat N] [--texture T]` (`--texture`: a fixed texture threshold instead of the
//! default one from the image's noise; `texture_threshold` in the JSON is the one used)
//! writes `DIR/disparity.pfm` and `DIR/disparity.json` (`sgm_ms`, image I/O excluded).
//! With `--repeat N` the matcher runs N times on the pair and `sgm_ms` is the median call
//! (a running LLVS reuses its matcher, so the calls after the first are the steady state;
//! `first_ms` is the first call, which also pays the workspace's first-touch page faults;
//! `min_ms` the fastest call, the least disturbed on a loaded machine).

use camera::Image;
use camera::formats::{decode_png, encode_pfm};
use std::time::Instant;
use vision::sgm::{Sgm, SgmParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let opt = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let pos: Vec<&String> = args
        .iter()
        .enumerate()
        .filter(|(i, a)| !a.starts_with("--") && (*i == 0 || !args[i - 1].starts_with("--")))
        .map(|(_, a)| a)
        .collect();
    if pos.len() < 2 {
        return Err(
            "usage: disparity LEFT.png RIGHT.png --max-disp N --out DIR [--bands B] [--repeat N] [--texture T]"
                .into(),
        );
    }
    let l = decode_png(&std::fs::read(pos[0])?)?.to_gray();
    let r = decode_png(&std::fs::read(pos[1])?)?.to_gray();
    let nd: usize = opt("--max-disp").ok_or("--max-disp N")?.parse()?;
    let bands: usize = opt("--bands").map(|s| s.parse()).transpose()?.unwrap_or(1);
    let repeat: usize = opt("--repeat")
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(1)
        .max(1);
    let out = std::path::PathBuf::from(opt("--out").ok_or("--out DIR")?);
    let mut params = SgmParams {
        num_disparities: nd,
        bands,
        ..SgmParams::default()
    };
    if let Some(t) = opt("--texture") {
        params.texture = vision::sgm::Texture::Fixed(t.parse()?);
    }
    let mut sgm = Sgm::new(params, l.width(), l.height())?;
    let mut disp = Image::new(l.width(), l.height(), 0.0f32);
    let mut times = Vec::with_capacity(repeat);
    for _ in 0..repeat {
        let t0 = Instant::now();
        sgm.compute(&l, &r, &mut disp)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let first = times[0];
    times.sort_by(f64::total_cmp);
    let ms = times[times.len() / 2];
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("disparity.pfm"), encode_pfm(&disp))?;
    std::fs::write(
        out.join("disparity.json"),
        format!(
            "{{\"sgm_ms\": {ms}, \"min_ms\": {}, \"first_ms\": {first}, \"calls\": {repeat}, \"texture_threshold\": {}}}\n",
            times[0],
            sgm.texture_threshold()
        ),
    )?;
    Ok(())
}
