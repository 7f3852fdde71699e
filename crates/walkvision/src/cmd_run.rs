//! `walkvision run SCENARIO`: runs a scenario end to end, in-process and deterministic
//! (default), or with `--distributed` as one `walkvision serve` child process per
//! component talking over Zenoh on 127.0.0.1. SIGINT (Ctrl-C) or SIGTERM ends either run
//! cleanly: logs finalised, summary printed (the children of a distributed run are sent
//! SIGINT and waited for).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use runtime::node::NodeReport;
use runtime::scenario::{Scenario, run_in_process_until};

/// Arguments of `walkvision run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); the default is the main job, the 10-step walk of the
    /// simulated HRP-2 driven by the motion generator (built in: works from any directory;
    /// a `scenarios/walk.toml` in the working directory takes precedence).
    #[arg(default_value = "scenarios/walk.toml")]
    pub scenario: PathBuf,
    /// Output directory: MCAP log(s) and summary.json.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// Run each component as its own process over Zenoh on loopback.
    #[arg(long)]
    pub distributed: bool,
    /// Override the scenario duration (s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Override the scenario seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn bar(len: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} ms {msg}")
    {
        pb.set_style(style);
    }
    pb
}

/// Run `walkvision run`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut sc = Scenario::from_file(&args.scenario).context("loading the scenario")?;
    if let Some(d) = args.duration {
        anyhow::ensure!(d.is_finite() && d > 0.0, "--duration {d} must be > 0");
        sc.duration_s = d;
    }
    if let Some(s) = args.seed {
        sc.seed = s;
    }
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    runtime::node::stop_on_interrupt(Arc::clone(&stop))?;
    if args.distributed {
        run_distributed(&sc, Some(out), args.quiet, &stop)
    } else {
        let pb = bar((sc.duration_s * 1e3) as u64, args.quiet);
        pb.set_message("in-process (simulated time)");
        let s = run_in_process_until(&sc, Some(out), |t| pb.set_position((t * 1e3) as u64), &stop)
            .with_context(|| format!("running scenario {}", sc.name))?;
        pb.finish_and_clear();
        print_summary(&s, out);
        navigation_report(&s, out)?;
        crate::grasp_report::report(&s, out)
    }
}

/// With a nav monitor in the run: the `navigation` section of `summary.json` and
/// `navigate.svg` ([`crate::nav_report`]).
fn navigation_report(s: &runtime::scenario::RunSummary, out: &Path) -> anyhow::Result<()> {
    let Some(nav) = crate::nav_report::section(s) else {
        return Ok(());
    };
    let p = out.join("summary.json");
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    let mut v: serde_json::Value = serde_json::from_str(&text)?;
    v["navigation"] = nav.clone();
    std::fs::write(&p, serde_json::to_string_pretty(&v)?)
        .with_context(|| format!("writing {}", p.display()))?;
    let room = out.join("room.toml");
    crate::nav_report::draw(s, room.exists().then_some(room.as_path()), out)?;
    println!(
        "  navigation: {}; goal {} m away, closest obstacle {} m, contacts {}, plans {}, replans {} ({})",
        if nav["success"].as_bool().unwrap_or(false) {
            "success"
        } else {
            "FAILED"
        },
        nav["distance_to_goal_m"],
        nav["min_distance_to_obstacles_m"],
        nav["contacts"],
        nav["plans"],
        nav["replans"],
        out.join("navigate.svg").display()
    );
    Ok(())
}

/// A component's summary for the terminal: whole when short, otherwise its scalar fields
/// (numbers, booleans, strings) up to a line's worth, then where the whole one is.
fn brief(summary: &serde_json::Value, report: &Path) -> String {
    const MAX: usize = 300;
    let whole = summary.to_string();
    if whole.len() <= MAX {
        return whole;
    }
    let mut line = String::new();
    if let Some(map) = summary.as_object() {
        for (k, v) in map {
            if v.is_number() || v.is_boolean() || v.is_string() {
                let field = format!("{k}: {v}");
                if line.len() + field.len() + 2 > MAX {
                    break;
                }
                if !line.is_empty() {
                    line.push_str(", ");
                }
                line.push_str(&field);
            }
        }
    }
    format!("{line} ... (whole summary in {})", report.display())
}

/// Yaw (rad) of a unit quaternion `(w, x, y, z)`.
fn yaw(q: &[f64]) -> f64 {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// What a person reads after a run; the raw data (configurations, per-component
/// summaries, message counts) is in `summary.json` and the log.
fn print_summary(s: &runtime::scenario::RunSummary, out: &Path) {
    println!(
        "scenario {}: {:.2} s simulated in {:.2} s wall ({:.1}x real time){}",
        s.scenario,
        s.sim_s,
        s.wall_s,
        s.realtime_factor,
        if s.interrupted { ", interrupted" } else { "" }
    );
    // the motion generator's summary (the component that reports the steps it walked)
    let mg = s
        .components
        .iter()
        .map(|(_, v)| v)
        .find(|v| v.get("steps_done").is_some());
    let num = |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64());
    let arr = |v: &serde_json::Value, k: &str| -> Option<Vec<f64>> {
        v.get(k)?
            .as_array()?
            .iter()
            .map(|x| x.as_f64())
            .collect::<Option<Vec<f64>>>()
    };
    let fell = s.fallen
        || mg
            .and_then(|v| v.get("fell"))
            .and_then(|v| v.as_bool())
            .unwrap_or(false);
    if let Some(v) = mg {
        let done = num(v, "steps_done").unwrap_or(0.0);
        match num(v, "steps_in_last_plan") {
            Some(p) => println!("  steps walked: {done:.0} (last plan: {p:.0} steps)"),
            None => println!("  steps walked: {done:.0}"),
        }
    }
    let (q0, q1) = (&s.initial_q, &s.final_q);
    if q0.len() >= 7 && q1.len() >= 7 {
        let d = (q1[0] - q0[0]).hypot(q1[1] - q0[1]);
        println!(
            "  walked {d:.3} m: waist from ({:.3}, {:.3}) to ({:.3}, {:.3}) m, yaw {:.1} -> {:.1} deg",
            q0[0],
            q0[1],
            q1[0],
            q1[1],
            yaw(&q0[3..7]).to_degrees(),
            yaw(&q1[3..7]).to_degrees()
        );
        // the walking engine's figures sit under "engine" in the motion generator's summary
        let engine = mg.map(|v| v.get("engine").unwrap_or(v));
        if let Some(v) = engine
            && let Some(p) = arr(v, "waist_planned")
            && p.len() >= 2
        {
            let e = (q1[0] - p[0]).hypot(q1[1] - p[1]);
            let yaw_err = arr(v, "waist_planned_quat")
                .filter(|pq| pq.len() == 4)
                .map(|pq| {
                    let d = yaw(&q1[3..7]) - yaw(&pq);
                    d.sin().atan2(d.cos()).to_degrees()
                });
            match yaw_err {
                Some(y) => println!(
                    "  final waist off the plan by {:.1} mm (x {:+.1}, y {:+.1} mm), yaw {y:+.2} deg",
                    e * 1e3,
                    (q1[0] - p[0]) * 1e3,
                    (q1[1] - p[1]) * 1e3
                ),
                None => println!("  final waist off the plan by {:.1} mm", e * 1e3),
            }
        }
    }
    println!("  fell: {}", if fell { "YES" } else { "no" });
    // the low-level vision server's summary (the component that counts processed frames)
    for (name, v) in s
        .components
        .iter()
        .filter(|(_, v)| v.get("frames_processed").is_some())
    {
        print_llvs(name, v);
    }
    let total: u64 = s.messages.iter().map(|(_, n)| n).sum();
    println!(
        "  {total} messages on {} topics; details in {}{}",
        s.messages.len(),
        out.join("summary.json").display(),
        s.mcap
            .as_ref()
            .map(|p| format!(", log {}", p.display()))
            .unwrap_or_default()
    );
}

/// The LLVS lines of the run summary: frames, detections, 3-D error, times per frame.
fn print_llvs(name: &str, v: &serde_json::Value) {
    let num = |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64());
    let frames = num(v, "frames_processed").unwrap_or(0.0);
    let size = v
        .get("image_size")
        .and_then(|s| s.as_array())
        .map(|a| {
            a.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join("x")
        })
        .unwrap_or_default();
    println!(
        "  {name}: {frames:.0} stereo pairs ({size}) processed, ball found in {:.0} ({:.1} %)",
        num(v, "balls_found").unwrap_or(0.0),
        100.0 * num(v, "detection_rate").unwrap_or(0.0)
    );
    if let Some(nf) = v.get("not_found").and_then(|x| x.as_object())
        && !nf.is_empty()
    {
        let parts: Vec<String> = nf.iter().map(|(k, n)| format!("{k} {n}")).collect();
        println!("    not found: {}", parts.join(", "));
    }
    if let Some(e) = v.get("ball_error_m")
        && let (Some(mean), Some(max)) = (num(e, "mean"), num(e, "max"))
    {
        println!(
            "    3-D error against the scene's ball: mean {:.1} mm, rms {:.1} mm, max {:.1} mm",
            mean * 1e3,
            num(e, "rms").unwrap_or(0.0) * 1e3,
            max * 1e3
        );
    }
    let ms = |k: &str| -> Option<(f64, f64)> {
        let x = v.get(k)?;
        Some((num(x, "mean")?, num(x, "max")?))
    };
    if let (Some(r), Some(p)) = (ms("render_ms"), ms("process_ms")) {
        println!(
            "    per frame (wall): render {:.1} ms (max {:.1}), processing {:.2} ms (max {:.2})",
            r.0, r.1, p.0, p.1
        );
    }
    if let Some(d) = ms("disparity_ms") {
        println!(
            "    disparity (SGM + depth summary): {:.1} ms (max {:.1})",
            d.0, d.1
        );
    }
}

fn free_port() -> anyhow::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free port")?;
    Ok(l.local_addr()?.port())
}

struct Proc {
    name: String,
    child: Child,
    report: PathBuf,
}

/// Sends SIGINT to `pid` (util-linux/procps `kill`; std has no signal API).
fn interrupt(pid: u32) {
    let _ = Command::new("kill")
        .arg("-INT")
        .arg(pid.to_string())
        .stderr(Stdio::null())
        .status();
}

fn run_distributed(
    sc: &Scenario,
    out: Option<&Path>,
    quiet: bool,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("locating the walkvision executable")?;
    let work = match out {
        Some(d) => d.to_owned(),
        None => std::env::temp_dir().join(format!("walkvision-run-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    // A seeded `[room]` is generated here, once, as in an in-process run: every process
    // reads the same `room.toml` instead of the base scene.
    let generated = sc
        .with_generated_room(&work)
        .with_context(|| format!("generating the room of scenario {}", sc.name))?;
    let sc = &generated;
    let port = match sc.distributed.port {
        0 => free_port()?,
        p => p,
    };
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let margin = sc.distributed.margin_s.max(0.0);
    let mut procs: Vec<Proc> = Vec::new();
    let t0 = Instant::now();
    for (i, entry) in sc.components.iter().enumerate() {
        let mut cfg = match sc.component_config(i) {
            toml::Value::Table(t) => t,
            _ => bail!("component {i} ({}): config must be a table", entry.kind),
        };
        let zenoh = toml::Value::try_from(&sc.distributed.zenoh)?;
        cfg.insert("zenoh".into(), zenoh);
        let name = cfg
            .get("name")
            .and_then(|v| v.as_str())
            .map(str::to_owned)
            .unwrap_or_else(|| entry.kind.replace('-', "_"));
        let cfg_path = work.join(format!("{name}.toml"));
        std::fs::write(&cfg_path, toml::to_string(&cfg)?)
            .with_context(|| format!("writing {}", cfg_path.display()))?;
        let report = work.join(format!("{name}.report.json"));
        let first = i == 0;
        let duration = if first {
            sc.duration_s + 2.0 * margin
        } else {
            sc.duration_s
        };
        let mut cmd = Command::new(&exe);
        cmd.arg("serve")
            .arg(&entry.kind)
            .arg("--config")
            .arg(&cfg_path)
            .arg("--robot")
            .arg(&sc.robot)
            .arg(if first { "--listen" } else { "--connect" })
            .arg(&endpoint)
            .arg("--duration")
            .arg(format!("{duration}"))
            .arg("--report")
            .arg(&report)
            .stdout(Stdio::null());
        if let Some(prio) = sc.distributed.rt_priority
            && matches!(
                entry.kind.as_str(),
                "robot" | "sim-robot" | "motion-generator" | "test-motion-generator"
            )
        {
            cmd.arg("--rt-priority").arg(prio.to_string());
        }
        if out.is_some() {
            cmd.arg("--record").arg(work.join(format!("{name}.mcap")));
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("spawning walkvision serve {}", entry.kind))?;
        procs.push(Proc {
            name,
            child,
            report,
        });
        if first {
            std::thread::sleep(Duration::from_secs_f64(margin));
        }
    }
    let total = sc.duration_s + 2.0 * margin;
    let pb = bar((total * 1e3) as u64, quiet);
    pb.set_message(format!(
        "distributed, {} processes on {endpoint}",
        procs.len()
    ));
    let mut failed = Vec::new();
    let mut interrupted = false;
    loop {
        if !interrupted && stop.load(Ordering::Relaxed) {
            // Ctrl-C in a terminal reaches the children too; a signal sent to this
            // process alone is forwarded. Each child then finalises its log and report.
            interrupted = true;
            pb.set_message("interrupted: stopping the components");
            for p in &procs {
                interrupt(p.child.id());
            }
        }
        let mut running = 0;
        for p in &mut procs {
            if p.child.try_wait()?.is_none() {
                running += 1;
            }
        }
        pb.set_position((t0.elapsed().as_secs_f64() * 1e3) as u64);
        if running == 0 {
            break;
        }
        if t0.elapsed().as_secs_f64() > total + 30.0 {
            for p in &mut procs {
                let _ = p.child.kill();
            }
            bail!(
                "distributed run did not finish within {:.0} s",
                total + 30.0
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    pb.finish_and_clear();
    println!(
        "scenario {} (distributed over {endpoint}): {:.1} s wall{}",
        sc.name,
        t0.elapsed().as_secs_f64(),
        if interrupted { ", interrupted" } else { "" }
    );
    for p in &mut procs {
        let status = p.child.wait()?;
        if !status.success() {
            failed.push(format!("{} exited with {status}", p.name));
            continue;
        }
        let text = std::fs::read_to_string(&p.report)
            .with_context(|| format!("reading {}", p.report.display()))?;
        let r: NodeReport = serde_json::from_str(&text)
            .with_context(|| format!("parsing {}", p.report.display()))?;
        println!(
            "  {}: {} ticks, period error p50 {:.0} us p99 {:.0} us max {:.0} us, {} ticks dropped, cpu {:.2} s / {:.1} s, rejected {}",
            r.component,
            r.ticks,
            r.jitter.p50_us,
            r.jitter.p99_us,
            r.jitter.max_us,
            r.jitter.skipped,
            r.cpu_s,
            r.wall_s,
            r.rejected.total()
        );
        println!("    {}", brief(&r.summary, &p.report));
    }
    if !failed.is_empty() {
        bail!("{}", failed.join("; "));
    }
    Ok(())
}
