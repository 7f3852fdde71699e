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

#[test]
fn walk_scenario_steps_do_not_allocate() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/walk.toml");
    let sc = Scenario::from_file(&path).unwrap();
    let mut s = build_in_process(&sc).unwrap();
    s.start().unwrap();
    // Warm up past the footstep request (0.5 s) into the walk.
    s.run_until(1_500_000_000, u64::MAX, |_| {}).unwrap();
    let before = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..3000 {
        s.step().unwrap();
    }
    let n = ALLOCS.load(Ordering::Relaxed) - before;
    assert_eq!(n, 0, "{n} allocations in 3000 steps (3 s of walking)");
}
