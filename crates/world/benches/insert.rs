//! Insertion of one 640 x 480 depth frame of a 6 x 5 x 3 m room (rays 0.5-4 m) at 2.5 cm,
//! with the dense per-frame bit set (default) and with the hashed key set; and writing the
//! resulting map as a `.bt`.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use world::{DepthImage, InsertOptions, Inserter, MapParams, OccupancyMap};

#[path = "room_scene.rs"]
mod room_scene;

fn bench(c: &mut Criterion) {
    let depth = room_scene::render();
    let (lo, hi) = depth
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), d| (a.min(*d), b.max(*d)));
    eprintln!("depth range {lo:.2}-{hi:.2} m (z), {} rays", depth.len());
    let img = DepthImage::new(room_scene::W, room_scene::H, &depth).expect("image");
    let k = room_scene::intrinsics();
    let pose = room_scene::pose();
    let opts = InsertOptions {
        max_range: Some(4.0),
    };
    let mut g = c.benchmark_group("insert_depth_640x480_2.5cm");
    g.sample_size(10);
    let mut ins = Inserter::new();
    g.bench_function("dense_bitset", |b| {
        b.iter(|| {
            let mut map = OccupancyMap::new(MapParams::default()).expect("map");
            black_box(
                ins.insert_depth(&mut map, &img, &k, &pose, &opts)
                    .expect("insert"),
            )
        })
    });
    // Second frame into an existing map (blocks already allocated).
    let mut map = OccupancyMap::new(MapParams::default()).expect("map");
    ins.insert_depth(&mut map, &img, &k, &pose, &opts)
        .expect("insert");
    g.bench_function("dense_bitset_existing_map", |b| {
        b.iter(|| {
            black_box(
                ins.insert_depth(&mut map, &img, &k, &pose, &opts)
                    .expect("insert"),
            )
        })
    });
    // The projective mode on the same frame, and its agreement with the ray mode.
    let mut proj_map = OccupancyMap::new(MapParams::default()).expect("map");
    let mut ray_map = OccupancyMap::new(MapParams::default()).expect("map");
    ins.insert_depth(&mut ray_map, &img, &k, &pose, &opts)
        .expect("insert");
    ins.insert_depth_projected(&mut proj_map, &img, &k, &pose, &opts)
        .expect("insert");
    let a = room_scene::agreement(&ray_map, &proj_map);
    eprintln!("projective vs ray mode: {a}");
    g.bench_function("projective", |b| {
        b.iter(|| {
            let mut map = OccupancyMap::new(MapParams::default()).expect("map");
            black_box(
                ins.insert_depth_projected(&mut map, &img, &k, &pose, &opts)
                    .expect("insert"),
            )
        })
    });
    let mut hashed = Inserter::with_scratch_limit(0);
    g.sample_size(10);
    g.bench_function("hashed_keyset", |b| {
        b.iter(|| {
            let mut map = OccupancyMap::new(MapParams::default()).expect("map");
            black_box(
                hashed
                    .insert_depth(&mut map, &img, &k, &pose, &opts)
                    .expect("insert"),
            )
        })
    });
    g.finish();
    c.bench_function("write_bt_one_frame", |b| {
        b.iter(|| {
            let mut out = Vec::new();
            black_box(world::write_bt(&map, &mut out).expect("bt"))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
