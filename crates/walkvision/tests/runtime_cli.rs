//! `walkvision run` and `walkvision serve` end to end (in-process and distributed).

use std::path::PathBuf;
use std::process::Command;

/// The binary, run from the workspace root (scenario and scene paths are relative to it).
fn exe() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_walkvision"));
    c.current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.."));
    c
}

/// The tests of this file run one at a time: the distributed ones run on the real clock,
/// and on a 2-core machine a concurrent in-process walk starves them past their timeouts.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn scenario() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/walk.toml")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wv-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn component<'a>(s: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    s["components"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c[0] == name)
        .map(|c| &c[1])
        .unwrap()
}

#[test]
fn run_in_process_is_deterministic_and_walks_ten_steps() {
    let _serial = serial();
    let (a, b) = (tmp("a"), tmp("b"));
    for d in [&a, &b] {
        let out = exe()
            .arg("run")
            .arg(scenario())
            .arg("--out")
            .arg(d)
            .arg("--quiet")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("real time"), "{text}");
        // what a person reads: steps, distance, error against the plan, falls; not the
        // raw configuration (that is in summary.json)
        assert!(text.contains("steps walked: 10"), "{text}");
        assert!(
            text.contains("walked 1.") && text.contains("off the plan by"),
            "{text}"
        );
        assert!(text.contains("fell: no"), "{text}");
        assert!(text.lines().count() <= 8, "{text}");
        assert!(text.lines().all(|l| l.len() < 120), "{text}");
    }
    let s = summary(&a);
    assert_eq!(component(&s, "motion_generator")["steps_done"], 10);
    assert_eq!(s["fallen"], false);
    assert!(s["realtime_factor"].as_f64().unwrap() > 1.0);
    let fa = std::fs::read(a.join("walk.mcap")).unwrap();
    let fb = std::fs::read(b.join("walk.mcap")).unwrap();
    assert!(fa == fb, "two runs with the same seed differ");
}

/// The distributed launcher on the protocol scenario (the test gait on the servo robot):
/// real processes, real Zenoh, the launcher's plumbing. The product walk over Zenoh is
/// `crates/runtime/tests/multi_process.rs`.
#[test]
fn run_distributed_spawns_serve_processes_that_walk() {
    let _serial = serial();
    let d = tmp("dist");
    let out = exe()
        .arg("run")
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/walk_test_gait.toml"))
        .arg("--distributed")
        .arg("--out")
        .arg(&d)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let report = |n: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join(format!("{n}.report.json"))).unwrap())
            .unwrap()
    };
    // The script (planner stand-in) counts steps across motion-generator resets.
    let script = report("footstep_script");
    assert_eq!(script["summary"]["completed"], 10, "{script}");
    // On a loaded machine the robot process can be starved past the sensor timeout: the
    // motion generator then stops, resets from the measured state and the script resends
    // the steps it has not seen acknowledged. Steps carry ids and the motion generator
    // keeps its acknowledgements across resets: a resent step already walked is dropped,
    // so the plan is walked exactly once however many resets there were.
    let mg = report("motion_generator");
    assert_eq!(mg["summary"]["steps_done_total"], 10, "{mg}");
    assert_eq!(mg["summary"]["last_step_done"], 10, "{mg}");
    let robot = report("robot");
    assert_eq!(robot["rejected"]["malformed"], 0);
    for n in ["robot", "motion_generator", "footstep_script"] {
        assert!(d.join(format!("{n}.mcap")).exists(), "{n}.mcap missing");
    }
}

/// A scenario with a seeded `[room]` run distributed: the launcher generates the room once
/// and every process reads it (the nav monitor measures against the room's obstacles), and
/// the terminal shows each component's summary briefly, not whole maps.
#[test]
fn run_distributed_generates_the_seeded_room_for_every_process() {
    let _serial = serial();
    let d = tmp("dist-room");
    let out = exe()
        .arg("run")
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/navigate.toml"))
        .args([
            "--distributed",
            "--duration",
            "3",
            "--seed",
            "4",
            "--quiet",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let room = d.join("room.toml");
    let generated = std::fs::read_to_string(&room).expect("room.toml written");
    assert!(generated.contains("obstacle"), "{generated}");
    for n in ["robot", "llvs", "world_model", "nav_monitor"] {
        let cfg = std::fs::read_to_string(d.join(format!("{n}.toml"))).unwrap();
        assert!(
            cfg.contains("room.toml"),
            "{n} does not read the room: {cfg}"
        );
    }
    assert!(text.lines().all(|l| l.len() < 600), "{text}");
}

#[test]
fn serve_robot_publishes_at_its_rate_and_reports() {
    let _serial = serial();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let out = exe()
        .args(["serve", "robot", "--duration", "2.0", "--listen"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ticks = r["ticks"].as_u64().unwrap();
    assert!(
        (1800..=2001).contains(&ticks),
        "{ticks} ticks in 2 s at 1 kHz"
    );
    assert_eq!(r["summary"]["mode"], "waiting");
    let bad = exe().args(["serve", "no-such-component"]).output().unwrap();
    assert!(!bad.status.success());
}

/// Sends SIGINT to `child` (as Ctrl-C would) and waits for it, at most `secs`.
fn interrupt_and_wait(child: &mut std::process::Child, secs: f64) -> std::process::ExitStatus {
    let st = Command::new("kill")
        .arg("-INT")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(st.success());
    let t0 = std::time::Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if t0.elapsed().as_secs_f64() > secs {
            let _ = child.kill();
            panic!("no exit within {secs} s of SIGINT");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn sigint_stops_serve_cleanly_with_a_complete_mcap_and_report() {
    let _serial = serial();
    let d = tmp("sigint-serve");
    std::fs::create_dir_all(&d).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mcap = d.join("robot.mcap");
    let report = d.join("robot.json");
    let mut child = exe()
        .args(["serve", "robot", "--listen"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--record")
        .arg(&mcap)
        .arg("--report")
        .arg(&report)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let st = interrupt_and_wait(&mut child, 10.0);
    assert!(st.success(), "exit status {st} after SIGINT");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["interrupted"], true, "{r}");
    let ticks = r["ticks"].as_u64().unwrap();
    assert!(ticks > 100, "{ticks} ticks");
    // The MCAP file was finalised (summary and footer written): it reads back whole.
    let msgs = runtime::record::read_mcap(&mcap).unwrap();
    let sensors = msgs.iter().filter(|m| m.0.ends_with("/sensors")).count() as u64;
    assert!(
        sensors + 2 >= ticks && sensors > 100,
        "{sensors} sensor messages for {ticks} ticks"
    );
}

#[test]
fn sigint_stops_an_in_process_run_with_a_complete_log_and_summary() {
    let _serial = serial();
    let d = tmp("sigint-run");
    let mut child = exe()
        .arg("run")
        .arg(scenario())
        .args(["--duration", "3600", "--quiet", "--out"])
        .arg(&d)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let st = interrupt_and_wait(&mut child, 20.0);
    assert!(st.success(), "exit status {st} after SIGINT");
    let s = summary(&d);
    assert_eq!(s["interrupted"], true);
    let sim_s = s["sim_s"].as_f64().unwrap();
    assert!(sim_s > 0.0 && sim_s < 3600.0, "{sim_s}");
    let msgs = runtime::record::read_mcap(&d.join("walk.mcap")).unwrap();
    let last = msgs.iter().map(|m| m.1).max().unwrap();
    assert!(
        (last as f64 * 1e-9 - sim_s).abs() < 0.01,
        "log ends at {} s, run at {sim_s} s",
        last as f64 * 1e-9
    );
}
