//! `Simulator::step` does not allocate after construction (counting global allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;
static COUNT: AtomicUsize = AtomicUsize::new(0);
static ON: AtomicBool = AtomicBool::new(false);

#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.load(Ordering::SeqCst) {
            COUNT.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn step_does_not_allocate() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/empty_room.toml");
    let mut scene = sim::Scene::from_file(path).unwrap();
    // Self-collision on too: its pairs and states are built at construction.
    scene.robot.as_mut().unwrap().self_collision = true;
    scene.objects = sim::Scene::from_toml_str(
        "[[object]]\nshape = { type = \"sphere\", radius = 0.1 }\nmass = 1.0\nposition = [1.0, 0.0, 0.3]\n\
         [[object]]\nshape = { type = \"box\", size = [0.2, 0.2, 0.2] }\nmass = 1.0\nposition = [1.0, 0.0, 0.6]\n",
    )
    .unwrap()
    .objects;
    let mut s = sim::Simulator::new(&scene, 1).unwrap();
    // Warm up: the first contact builds the restitution table once.
    for _ in 0..50 {
        s.step();
    }
    ON.store(true, Ordering::SeqCst);
    for _ in 0..500 {
        s.step();
    }
    ON.store(false, Ordering::SeqCst);
    assert_eq!(COUNT.load(Ordering::SeqCst), 0, "allocations in step()");
}
