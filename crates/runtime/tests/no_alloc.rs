//! The in-process per-tick path (scheduler step, routing, robot and motion generator
//! ticks) does not allocate once running.

// A counting global allocator needs `unsafe impl GlobalAlloc`; it only forwards to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use runtime::scenario::{Scenario, build_in_process};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

// Forwards every call to the system allocator, counting allocations.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// Builds and starts `scenario`, runs it to `warm_ns`, then counts the allocations of the
/// next `n` base steps (1 ms each).
/// The counter is global: one measurement at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn allocations_after(sc: &Scenario, warm_ns: u64, n: usize) -> u64 {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut s = build_in_process(sc).unwrap();
    s.start().unwrap();
    s.run_until(warm_ns, u64::MAX, |_| {}).unwrap();
    let before = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..n {
        s.step().unwrap();
    }
    ALLOCS.load(Ordering::Relaxed) - before
}

/// The product walk: simulated HRP-2, the real motion generator (walk pattern generator +
/// stabilizer at 200 Hz), the footstep script.
#[test]
fn walk_scenario_steps_do_not_allocate() {
    let path = PathBuf::from(ROOT).join("scenarios/walk.toml");
    let mut sc = Scenario::from_file(&path).unwrap();
    let scene = toml::Value::String(format!("{ROOT}/scenes/empty_room.toml"));
    sc.components[0].config["backend"]["scene"] = scene.clone();
    sc.components[1].config["engine"]["scene"] = scene;
    // The footstep request (0.5 s) builds the walk's generator (one allocation event);
    // warm up past it, into the first swing (4.5 s), then 3 s of walking: single and
    // double supports, stabilizer on, steps completing.
    let n = allocations_after(&sc, 5_000_000_000, 3000);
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
