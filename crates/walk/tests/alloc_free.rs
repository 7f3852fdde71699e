//! The streaming generator never allocates per tick (nor when steps are appended or a stop
//! is requested): a counting global allocator proves it.
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use walk::{PlanFrame, PlanSpec, StepSpec, WalkGenerator, WalkParams};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator; only counts calls made on an armed thread.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = ALLOCS.load(Ordering::Relaxed);
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, ALLOCS.load(Ordering::Relaxed) - before)
}

#[test]
fn ticks_appends_and_stops_do_not_allocate() {
    let (m, q0) = common::hrp2();
    for stages in [1, 2, 3, 4] {
        let p = WalkParams {
            stages,
            ..WalkParams::default()
        };
        // long enough that the deepest pipeline (4 stages) can still append after 200 ticks
        let mut g = WalkGenerator::new(&m, &p, &PlanSpec::straight(7, 0.2, 0.21), &q0).unwrap();
        // the counter works
        let (_, n) = counted(|| vec![1.0f64; 8]);
        assert_eq!(n, 1);
        let extra = [
            StepSpec::new(0.2, 0.21, 0.0),
            StepSpec::new(0.2, -0.21, 0.0),
        ];
        let (ticks, n) = counted(|| {
            let mut ticks = 0usize;
            for _ in 0..200 {
                g.tick().unwrap();
                ticks += 1;
            }
            g.append_steps(&extra, PlanFrame::Relative).unwrap();
            for _ in 0..1200 {
                g.tick().unwrap();
                ticks += 1;
            }
            g.request_stop();
            while g.tick().unwrap().is_some() {
                ticks += 1;
            }
            ticks
        });
        assert!(ticks > 2000);
        assert_eq!(
            n, 0,
            "{n} allocations over {ticks} ticks (stages = {stages})"
        );
    }
}
