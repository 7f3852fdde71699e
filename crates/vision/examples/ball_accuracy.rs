//! The seeded ball study: `cargo run --release -p walkvision-vision --example
//! ball_accuracy -- [N] [OUT_DIR]` renders N (default 120) pink-ball pairs (640x480,
//! depth 0.5-3 m, one in three partly occluded), detects and triangulates the ball and
//! writes `OUT_DIR/ball_accuracy.csv` and `OUT_DIR/ball_error.svg` (error against
//! distance); prints the error statistics per depth band.

use std::fmt::Write as _;
use std::path::PathBuf;
use vision::ball::{BallDetector, BallParams, Detection};
use vision::synthetic::{Rig, ball_case};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(120);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "out/ball".into()));
    std::fs::create_dir_all(&out)?;
    let rig = Rig::vga();
    let geom = rig.geometry();
    let mut det = BallDetector::new(BallParams::default(), rig.width, rig.height);
    let mut csv = String::from("index,z_true,occluded,found,error_m,sigma_z_m,ex,ey,ez\n");
    let mut rows = Vec::new();
    for i in 0..n {
        let case = ball_case(2026, i, &rig);
        let pair = case.scene.render_pair(&rig);
        match det.detect(&pair.left.rgb, &pair.right.rgb, &geom)? {
            Detection::Found(b) => {
                let e: Vec<f64> = (0..3).map(|k| b.position[k] - case.centre[k]).collect();
                let err = e.iter().map(|x| x * x).sum::<f64>().sqrt();
                writeln!(
                    csv,
                    "{i},{:.4},{},1,{err:.6},{:.6},{:.6},{:.6},{:.6}",
                    case.centre[2],
                    u8::from(case.occluded),
                    b.covariance[(2, 2)].sqrt(),
                    e[0],
                    e[1],
                    e[2]
                )?;
                rows.push((case.centre[2], err, case.occluded, true));
            }
            Detection::NotFound(why) => {
                writeln!(
                    csv,
                    "{i},{:.4},{},0,,,,,",
                    case.centre[2],
                    u8::from(case.occluded)
                )?;
                eprintln!(
                    "case {i} (z {:.2}, occluded {}): {}",
                    case.centre[2],
                    case.occluded,
                    why.describe()
                );
                rows.push((case.centre[2], f64::NAN, case.occluded, false));
            }
        }
    }
    std::fs::write(out.join("ball_accuracy.csv"), &csv)?;
    let found = rows.iter().filter(|r| r.3).count();
    println!("{found}/{n} found");
    for (lo, hi) in [(0.5, 0.75), (0.75, 1.25), (1.25, 2.0), (2.0, 3.0)] {
        for occ in [false, true] {
            let mut e: Vec<f64> = rows
                .iter()
                .filter(|r| r.3 && r.0 >= lo && r.0 < hi && r.2 == occ)
                .map(|r| r.1)
                .collect();
            if e.is_empty() {
                continue;
            }
            e.sort_by(f64::total_cmp);
            let mean = e.iter().sum::<f64>() / e.len() as f64;
            println!(
                "z {lo:.2}-{hi:.2} m, {}: n {}, mean {:.1} mm, median {:.1} mm, max {:.1} mm",
                if occ { "occluded" } else { "clear" },
                e.len(),
                mean * 1e3,
                e[e.len() / 2] * 1e3,
                e[e.len() - 1] * 1e3
            );
        }
    }
    // Error against distance, log scale.
    let (w, h, m) = (640.0, 400.0, 60.0);
    let ymin: f64 = 1e-4;
    let ymax: f64 = 0.2;
    let px = |z: f64| m + (z - 0.5) / 2.5 * (w - 2.0 * m);
    let py =
        |e: f64| h - m - (e.max(ymin).ln() - ymin.ln()) / (ymax.ln() - ymin.ln()) * (h - 2.0 * m);
    let mut svg = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}' font-family='sans-serif' font-size='12'>\n<rect width='100%' height='100%' fill='white'/>\n<text x='{}' y='20' text-anchor='middle'>Ball 3-D error against distance ({n} seeded cases, 640x480, B = 0.12 m)</text>\n",
        w / 2.0
    );
    for e in [1e-4, 1e-3, 1e-2, 1e-1] {
        writeln!(
            svg,
            "<line x1='{m}' x2='{}' y1='{y}' y2='{y}' stroke='#ddd'/><text x='{}' y='{}' text-anchor='end'>{} mm</text>",
            w - m,
            m - 5.0,
            py(e) + 4.0,
            e * 1e3,
            y = py(e)
        )?;
    }
    for z in [0.5, 1.0, 1.5, 2.0, 2.5, 3.0] {
        writeln!(
            svg,
            "<line x1='{x}' x2='{x}' y1='{m}' y2='{}' stroke='#ddd'/><text x='{x}' y='{}' text-anchor='middle'>{z} m</text>",
            h - m,
            h - m + 18.0,
            x = px(z)
        )?;
    }
    writeln!(
        svg,
        "<line x1='{m}' x2='{}' y1='{y}' y2='{y}' stroke='red' stroke-dasharray='4'/><text x='{}' y='{}' fill='red'>1 cm goal</text>",
        w - m,
        w - m - 60.0,
        py(0.01) - 4.0,
        y = py(0.01)
    )?;
    for r in rows.iter().filter(|r| r.3) {
        let c = if r.2 { "#e67e22" } else { "#2471a3" };
        writeln!(
            svg,
            "<circle cx='{:.1}' cy='{:.1}' r='3' fill='{c}'/>",
            px(r.0),
            py(r.1)
        )?;
    }
    writeln!(
        svg,
        "<text x='{}' y='{}' text-anchor='middle'>true depth</text><circle cx='{}' cy='40' r='4' fill='#2471a3'/><text x='{}' y='44'>clear</text><circle cx='{}' cy='40' r='4' fill='#e67e22'/><text x='{}' y='44'>partly occluded</text></svg>",
        w / 2.0,
        h - 15.0,
        m + 10.0,
        m + 18.0,
        m + 80.0,
        m + 88.0
    )?;
    std::fs::write(out.join("ball_error.svg"), svg)?;
    Ok(())
}
