//! The in-process per-tick path (scheduler step, routing, robot and motion generator
//! ticks) does not allocate once running.

// A counting global allocator needs `unsafe impl GlobalAlloc`; it only forwards to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use runtime::components::build_component;
use runtime::scenario::{Scenario, build_in_process};
use runtime::{ComponentSpec, InProcess, Io, Task};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Only the allocations of the measuring test's thread count (not the harness's).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

thread_local! {
    /// Set while a counted task ticks: its allocations are traced to their caller.
    static IN_TICK: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// Set while a trace is taken (the trace itself allocates).
    static TRACING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Allocations of rayon's global job queue seen inside counted ticks (not counted in
/// `ALLOCS`): a thread outside the pool that hands work to it pushes into crossbeam's
/// injector, which allocates one block per 63 jobs. That is the thread pool's own amortised
/// bookkeeping (one 1.5 kB block per 63 parallel calls), not the component's processing.
static POOL_ALLOCS: AtomicU64 = AtomicU64::new(0);

fn count() {
    if !COUNTING.with(|c| c.get()) || TRACING.with(|t| t.get()) {
        return;
    }
    if IN_TICK.with(|c| c.get()) {
        TRACING.with(|t| t.set(true));
        let trace = std::backtrace::Backtrace::force_capture().to_string();
        TRACING.with(|t| t.set(false));
        if trace.contains("crossbeam_deque::deque::Injector") {
            POOL_ALLOCS.fetch_add(1, Ordering::Relaxed);
            return;
        }
    }
    ALLOCS.fetch_add(1, Ordering::Relaxed);
}

// Forwards every call to the system allocator, counting allocations.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// The counter is global: one measurement at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Counting this thread's allocations, and the measurement lock; on drop the counting
/// stops before the lock is released (fields drop in order): the finished test's thread
/// goes on allocating (the harness's report, thread-locals' destructors), which counted
/// into the next test's measurement once.
struct Measuring {
    _counting: CountingOff,
    _serial: std::sync::MutexGuard<'static, ()>,
}

/// Turns this thread's counting off when dropped.
struct CountingOff;

impl Drop for CountingOff {
    fn drop(&mut self) {
        COUNTING.with(|c| c.set(false));
    }
}

/// Takes the measurement lock and counts this thread's allocations until dropped.
fn measuring() -> Measuring {
    let serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    COUNTING.with(|c| c.set(true));
    Measuring {
        _counting: CountingOff,
        _serial: serial,
    }
}

/// Builds and starts `scenario`, runs it to `warm_ns`, then counts the allocations of the
/// next `n` base steps (1 ms each).
fn allocations_after(sc: &Scenario, warm_ns: u64, n: usize) -> u64 {
    let _m = measuring();
    let mut s = build_in_process(sc).unwrap();
    s.start().unwrap();
    s.run_until(warm_ns, u64::MAX, |_| {}).unwrap();
    let before = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..n {
        s.step().unwrap();
    }
    ALLOCS.load(Ordering::Relaxed) - before
}

fn product_walk() -> Scenario {
    let path = PathBuf::from(ROOT).join("scenarios/walk.toml");
    let mut sc = Scenario::from_file(&path).unwrap();
    let scene = toml::Value::String(format!("{ROOT}/scenes/empty_room.toml"));
    sc.components[0].config["backend"]["scene"] = scene.clone();
    sc.components[1].config["engine"]["scene"] = scene;
    sc
}

/// Counts the allocations made inside the wrapped task's `tick`.
struct Counted {
    inner: Box<dyn Task>,
    allocs: &'static AtomicU64,
}

impl Task for Counted {
    fn spec(&self) -> ComponentSpec {
        self.inner.spec()
    }
    fn start(&mut self, io: &mut Io) -> runtime::Result<()> {
        self.inner.start(io)
    }
    fn tick(&mut self, io: &mut Io) -> runtime::Result<()> {
        let before = ALLOCS.load(Ordering::Relaxed);
        IN_TICK.with(|c| c.set(true));
        let r = self.inner.tick(io);
        IN_TICK.with(|c| c.set(false));
        self.allocs
            .fetch_add(ALLOCS.load(Ordering::Relaxed) - before, Ordering::Relaxed);
        r
    }
    fn stop(&mut self, io: &mut Io) -> runtime::Result<()> {
        self.inner.stop(io)
    }
    fn summary(&self) -> serde_json::Value {
        self.inner.summary()
    }
}

static MG_ALLOCS: AtomicU64 = AtomicU64::new(0);
static SCRIPT_ALLOCS: AtomicU64 = AtomicU64::new(0);

/// The product walk's motion generator (walk pattern generator + stabilizer at 200 Hz,
/// the real engine) and footstep script: their ticks never allocate while walking.
#[test]
fn walk_engine_ticks_do_not_allocate_while_walking() {
    let _m = measuring();
    let sc = product_walk();
    let mut s = InProcess::new(&sc.robot);
    let counted = [(1, &MG_ALLOCS), (2, &SCRIPT_ALLOCS)];
    for (i, e) in sc.components.iter().enumerate() {
        let task = build_component(&e.kind, sc.component_config(i)).unwrap();
        match counted.iter().find(|(k, _)| *k == i) {
            Some((_, c)) => s
                .add(Box::new(Counted {
                    inner: task,
                    allocs: c,
                }))
                .unwrap(),
            None => s.add(task).unwrap(),
        }
    }
    s.start().unwrap();
    // The footstep request (0.5 s) builds the walk's generator (one allocation event);
    // warm up past it, into the first swing (4.5 s).
    s.run_until(5_000_000_000, u64::MAX, |_| {}).unwrap();
    MG_ALLOCS.store(0, Ordering::Relaxed);
    SCRIPT_ALLOCS.store(0, Ordering::Relaxed);
    // 6 s of walking: single and double supports, stabilizer on, 4 steps completing.
    s.run_until(11_000_000_000, u64::MAX, |_| {}).unwrap();
    let done = s.summary("motion_generator").unwrap()["steps_done"]
        .as_u64()
        .unwrap();
    assert!(done >= 4, "{done} steps done");
    let (m, c) = (
        MG_ALLOCS.load(Ordering::Relaxed),
        SCRIPT_ALLOCS.load(Ordering::Relaxed),
    );
    assert_eq!(m, 0, "{m} allocations in 1200 motion-generator ticks");
    assert_eq!(c, 0, "{c} allocations in 600 footstep-script ticks");
}

/// The whole product walk (scheduler, simulated robot, motion generator, script).
#[test]
fn walk_scenario_steps_do_not_allocate() {
    // Warm up past the footstep request (0.5 s, which builds the walk's generator) into
    // the first swing (4.5 s), then 3 s of walking.
    let n = allocations_after(&product_walk(), 5_000_000_000, 3000);
    assert_eq!(n, 0, "{n} allocations in 3000 steps (3 s of walking)");
}

/// The protocol-test scenario: fixed-base servo robot and the TestGait test engine.
#[test]
fn test_gait_scenario_steps_do_not_allocate() {
    let path = PathBuf::from(ROOT).join("scenarios/walk_test_gait.toml");
    let sc = Scenario::from_file(&path).unwrap();
    // Warm up past the footstep request (0.5 s) into the walk.
    let n = allocations_after(&sc, 1_500_000_000, 3000);
    assert_eq!(n, 0, "{n} allocations in 3000 steps (3 s of walking)");
}

static LLVS_ALLOCS: AtomicU64 = AtomicU64::new(0);

/// The low-level vision server's per-frame processing (render the stereo pair and the
/// wide frame, detect the ball, SGM and the depth summary, images for the log) does not
/// allocate once every stage has run once.
#[test]
fn llvs_frames_do_not_allocate() {
    let _m = measuring();
    let path = PathBuf::from(ROOT).join("scenarios/look_at_ball.toml");
    let mut sc = Scenario::from_file(&path).unwrap();
    // Quarter-size images keep the test quick; every stage still runs.
    sc.components[1].config["image_scale"] = toml::Value::Float(0.25);
    sc.components[1].config["max_disparity"] = toml::Value::Integer(32);
    let mut s = InProcess::new(&sc.robot);
    for (i, e) in sc.components.iter().enumerate() {
        let task = build_component(&e.kind, sc.component_config(i)).unwrap();
        if e.kind == "llvs" {
            s.add(Box::new(Counted {
                inner: task,
                allocs: &LLVS_ALLOCS,
            }))
            .unwrap();
        } else {
            s.add(task).unwrap();
        }
    }
    s.start().unwrap();
    // Past the first capture, disparity map and image log (all due at t = 0).
    s.run_until(300_000_000, u64::MAX, |_| {}).unwrap();
    let before = s.summary("llvs").unwrap();
    LLVS_ALLOCS.store(0, Ordering::Relaxed);
    // 0.7 s: 21 captures, 3-4 disparity maps, 7 image logs.
    s.run_until(1_000_000_000, u64::MAX, |_| {}).unwrap();
    let after = s.summary("llvs").unwrap();
    let frames =
        after["frames_processed"].as_u64().unwrap() - before["frames_processed"].as_u64().unwrap();
    assert!(frames >= 20, "{frames} frames");
    let n = LLVS_ALLOCS.load(Ordering::Relaxed);
    let pool = POOL_ALLOCS.load(Ordering::Relaxed);
    eprintln!("{frames} LLVS frames: {n} allocations, {pool} in rayon's job queue");
    assert_eq!(n, 0, "{n} allocations in {frames} LLVS frames");
}

static WM_ALLOCS: AtomicU64 = AtomicU64::new(0);

/// The world model's per-range-map processing (pose at the capture instant, ray insertion,
/// 2-D projection, the changed window on `map`) does not allocate once running, also while
/// the map grows (the robot pans its head over the room): the map's blocks, the insertion
/// buffers and the grids are allocated up front.
#[test]
fn world_model_ticks_do_not_allocate_while_the_map_grows() {
    let _m = measuring();
    let path = PathBuf::from(ROOT).join("scenarios/navigate.toml");
    let sc = Scenario::from_file(&path).unwrap();
    let mut s = InProcess::new(&sc.robot);
    for (i, e) in sc.components.iter().enumerate() {
        // The robot stands and pans its head: no goal, no referee.
        if e.kind == "planner" || e.kind == "nav-monitor" {
            continue;
        }
        let mut cfg = sc.component_config(i);
        if e.kind == "llvs" {
            // Quarter-size images keep the test quick.
            cfg["image_scale"] = toml::Value::Float(0.25);
            cfg["max_disparity"] = toml::Value::Integer(32);
            cfg["cloud_stride"] = toml::Value::Integer(2);
        }
        let task = build_component(&e.kind, cfg).unwrap();
        if e.kind == "world-model" {
            s.add(Box::new(Counted {
                inner: task,
                allocs: &WM_ALLOCS,
            }))
            .unwrap();
        } else {
            s.add(task).unwrap();
        }
    }
    s.start().unwrap();
    // Past the first range maps (the LLVS's first disparity map is due at t = 0).
    s.run_until(1_500_000_000, u64::MAX, |_| {}).unwrap();
    let before = s.summary("world_model").unwrap();
    WM_ALLOCS.store(0, Ordering::Relaxed);
    // 4 s of the head's pan sweep: the map grows.
    s.run_until(5_500_000_000, u64::MAX, |_| {}).unwrap();
    let after = s.summary("world_model").unwrap();
    let frames = after["frames"].as_u64().unwrap() - before["frames"].as_u64().unwrap();
    let voxels = |v: &serde_json::Value| {
        v["voxels"]["occupied"].as_u64().unwrap() + v["voxels"]["free"].as_u64().unwrap()
    };
    assert!(frames >= 10, "{frames} range maps inserted");
    assert!(
        voxels(&after) > voxels(&before) * 11 / 10,
        "the map hardly grew: {} -> {} voxels",
        voxels(&before),
        voxels(&after)
    );
    let n = WM_ALLOCS.load(Ordering::Relaxed);
    let pool = POOL_ALLOCS.load(Ordering::Relaxed);
    eprintln!("{frames} range maps: {n} allocations, {pool} in rayon's job queue");
    assert_eq!(n, 0, "{n} allocations in {frames} world-model range maps");
}

static GRASP_ALLOCS: AtomicU64 = AtomicU64::new(0);

/// The grasp scenario's motion generator (walk through the stack of tasks, grasp
/// controllers, ball tracker) and its referee: their ticks never allocate while the robot
/// walks, tracks the ball (detections fused, the gaze inserted) and publishes its commands
/// and statuses.
#[test]
fn grasp_motion_and_referee_ticks_do_not_allocate() {
    let _m = measuring();
    let path = PathBuf::from(ROOT).join("scenarios/grasp_ball.toml");
    let dir = std::env::temp_dir().join(format!("wv-noalloc-grasp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sc = Scenario::from_file(&path)
        .unwrap()
        .with_generated_room(&dir)
        .unwrap();
    let mut s = InProcess::new(&sc.robot);
    for (i, e) in sc.components.iter().enumerate() {
        let task = build_component(&e.kind, sc.component_config(i)).unwrap();
        if e.kind == "grasp-motion" || e.kind == "grasp-referee" {
            s.add(Box::new(Counted {
                inner: task,
                allocs: &GRASP_ALLOCS,
            }))
            .unwrap();
        } else {
            s.add(task).unwrap();
        }
    }
    s.start().unwrap();
    // Past the first ticks (the gaze's insertion, the first detections).
    s.run_until(200_000_000, u64::MAX, |_| {}).unwrap();
    GRASP_ALLOCS.store(0, Ordering::Relaxed);
    s.run_until(1_200_000_000, u64::MAX, |_| {}).unwrap();
    let m = s.summary("grasp_motion").unwrap();
    let used = m["detections_used"].as_u64().unwrap();
    assert!(used >= 30, "{used} detections used");
    let n = GRASP_ALLOCS.load(Ordering::Relaxed);
    eprintln!("grasp motion and referee over 1 s: {n} allocations");
    assert_eq!(
        n, 0,
        "{n} allocations in 1 s of grasp-motion and referee ticks"
    );
}
