//! Rendering benchmarks: the furnished room (over 200 primitives plus the robot) through
//! the HRP-2's cameras: the 640 x 480 stereo pair (RGB, depth, ids; posing included) and
//! the 320 x 240 wide-angle camera. Goals: <= 15 ms for the pair and <= 3 ms for the wide
//! frame on two cores.

use criterion::{Criterion, criterion_group, criterion_main};
use sim::render::{Frame, Renderer};
use sim::{Scene, Simulator};

fn setup() -> (Simulator, Renderer) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenes/furnished_room.toml"
    );
    let scene = Scene::from_file(path).expect("the furnished room scene");
    let sim = Simulator::new(&scene, 0).expect("simulator");
    let r = Renderer::new(&scene, &sim, &mut |p: &std::path::Path| {
        std::fs::read(p).map_err(|e| e.to_string())
    })
    .expect("renderer");
    (sim, r)
}

fn bench(c: &mut Criterion) {
    let (sim, mut r) = setup();
    let (l, rr, w) = (
        r.camera_index("left").expect("left"),
        r.camera_index("right").expect("right"),
        r.camera_index("wide").expect("wide"),
    );
    let (meshes, tris) = r.triangle_count();
    eprintln!("furnished room: {meshes} meshes, {tris} triangles");
    let mut fl = r.new_frame(l);
    let mut fr = r.new_frame(rr);
    let mut fw = r.new_frame(w);
    c.bench_function("render_stereo_640x480_furnished_room", |b| {
        b.iter(|| {
            r.pose(&sim);
            r.render_camera(l, sim.time, &mut fl);
            r.render_camera(rr, sim.time, &mut fr);
        })
    });
    eprintln!("triangles drawn (right): {}", r.last_triangle_count());
    c.bench_function("render_wide_320x240_furnished_room", |b| {
        b.iter(|| {
            r.pose(&sim);
            r.render_camera(w, sim.time, &mut fw);
        })
    });
    let mut all: Vec<Frame> = Vec::new();
    c.bench_function("render_all_three_cameras_furnished_room", |b| {
        b.iter(|| r.render(&sim, &mut all))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
