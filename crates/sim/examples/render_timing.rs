//! Wall-clock and CPU time of rendering the furnished room (for a loaded machine, where
//! criterion's wall-clock figures include the time other processes hold the cores).
//!
//! `cargo run --release -p walkvision-sim --example render_timing [N] [portable]`
//! (`portable`: the baseline instruction set only, see `Renderer::set_portable`)
//!
//! It also prints a checksum (FNV-1a) of the last frames' RGB, depth and id images, so a
//! change to the rasteriser can be checked to leave the images bit-for-bit unchanged.

use sim::render::Renderer;
use sim::{Scene, Simulator};

/// Process CPU time (user + system) in seconds, from /proc/self/stat (Linux).
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = 100.0; // USER_HZ
    let ut: f64 = f.get(11).and_then(|x| x.parse().ok()).unwrap_or(0.0);
    let st: f64 = f.get(12).and_then(|x| x.parse().ok()).unwrap_or(0.0);
    (ut + st) / tick
}

/// FNV-1a over the bytes of a frame's images.
fn checksum(frames: &[&sim::render::Frame]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: u8| {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    };
    for f in frames {
        for p in f.rgb.data() {
            p.iter().for_each(|&b| eat(b));
        }
        for d in f.depth.data() {
            d.to_bits().to_le_bytes().iter().for_each(|&b| eat(b));
        }
        for i in f.ids.data() {
            i.to_le_bytes().iter().for_each(|&b| eat(b));
        }
    }
    h
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|x| x.parse().ok())
        .unwrap_or(100);
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenes/furnished_room.toml"
    );
    let scene = Scene::from_file(path).expect("scene");
    let sim = Simulator::new(&scene, 0).expect("simulator");
    let mut r = Renderer::new(&scene, &sim, &mut |p: &std::path::Path| {
        std::fs::read(p).map_err(|e| e.to_string())
    })
    .expect("renderer");
    r.set_portable(std::env::args().nth(2).as_deref() == Some("portable"));
    let (l, rr, w) = (
        r.camera_index("left").expect("left"),
        r.camera_index("right").expect("right"),
        r.camera_index("wide").expect("wide"),
    );
    let (mut fl, mut fr, mut fw) = (r.new_frame(l), r.new_frame(rr), r.new_frame(w));
    for (label, cams) in [
        ("stereo 640x480 pair", vec![l, rr]),
        ("wide 320x240", vec![w]),
    ] {
        let (t0, c0) = (std::time::Instant::now(), cpu_seconds());
        for _ in 0..n {
            r.pose(&sim);
            for &k in &cams {
                let f = if k == l {
                    &mut fl
                } else if k == rr {
                    &mut fr
                } else {
                    &mut fw
                };
                r.render_camera(k, sim.time, f);
            }
        }
        let wall = t0.elapsed().as_secs_f64() / n as f64 * 1e3;
        let cpu = (cpu_seconds() - c0) / n as f64 * 1e3;
        println!(
            "{label}: wall {wall:.2} ms, CPU {cpu:.2} ms per frame ({} threads)",
            rayon::current_num_threads()
        );
    }
    println!(
        "checksum of the frames: {:016x}",
        checksum(&[&fl, &fr, &fw])
    );
}
