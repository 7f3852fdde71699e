//! A* on a 10 x 10 m map at 2.5 cm (400 x 400 cells): a room with walls and box obstacles,
//! from one corner to the opposite one; and replanning after a map change (a new obstacle on
//! the path: the cost map updated where the grid changed, then A*; and the same with the cost
//! map rebuilt in full).

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use plan::{CostMap, PlanParams, Planner};
use std::hint::black_box;
use world::{Grid2d, Occupancy};

/// The 10 x 10 m room: outer walls, an inner wall with a door, boxes.
pub fn room() -> Grid2d {
    let n = 400usize;
    let mut cells = vec![Occupancy::Free; n * n];
    let mut fill = |x0: f64, y0: f64, x1: f64, y1: f64| {
        for j in (y0 / 0.025) as usize..(y1 / 0.025) as usize {
            for i in (x0 / 0.025) as usize..(x1 / 0.025) as usize {
                cells[j * n + i] = Occupancy::Occupied;
            }
        }
    };
    // Outer walls, an inner wall with a door, boxes.
    fill(0.0, 0.0, 10.0, 0.1);
    fill(0.0, 9.9, 10.0, 10.0);
    fill(0.0, 0.0, 0.1, 10.0);
    fill(9.9, 0.0, 10.0, 10.0);
    fill(5.0, 0.0, 5.1, 7.0);
    fill(2.0, 3.0, 3.0, 4.0);
    fill(7.0, 5.0, 8.0, 6.5);
    fill(6.5, 1.5, 7.5, 2.5);
    Grid2d {
        x0: 0.0,
        y0: 0.0,
        resolution: 0.025,
        width: n,
        height: n,
        cells,
    }
}

/// Start and goal of the benchmark query (m): either side of the inner wall.
pub const QUERY: ((f64, f64), (f64, f64)) = ((1.0, 1.0), (9.0, 1.0));

/// The room with a new obstacle on the path (0.5 x 1.5 m next to the door).
pub fn changed(grid: &Grid2d) -> Grid2d {
    let mut changed = grid.clone();
    for j in 300..320 {
        for i in 200..260 {
            changed.cells[j * 400 + i] = Occupancy::Occupied;
        }
    }
    changed
}

fn bench(c: &mut Criterion) {
    let grid = room();
    let params = PlanParams::default();
    let map = CostMap::new(&grid, &params).expect("cost map");
    let mut planner = Planner::new();
    let (start, goal) = QUERY;
    let p = planner.plan(&map, start, goal).expect("path");
    eprintln!(
        "path length {:.2} m, cost {:.2}, {} cells expanded",
        p.length, p.cost, p.expanded
    );
    c.bench_function("astar_10x10m_2.5cm", |b| {
        b.iter(|| black_box(planner.plan(&map, start, goal).expect("path")))
    });
    c.bench_function("cost_map_10x10m_2.5cm", |b| {
        b.iter(|| black_box(CostMap::new(&grid, &params).expect("cost map")))
    });
    let changed = changed(&grid);
    let mut probe = map.clone();
    let stats = probe.update(&changed).expect("update");
    let p = planner.plan(&probe, start, goal).expect("path");
    eprintln!(
        "after the change: {stats:?}; path length {:.2} m, {} cells expanded",
        p.length, p.expanded
    );
    // The map as it was before each run and the planner's query on it (not timed), then the
    // incremental update and A* (as the planner component replans).
    let planner = std::cell::RefCell::new(planner);
    c.bench_function("replan_after_change_10x10m_2.5cm", |b| {
        b.iter_batched_ref(
            || {
                let m = map.clone();
                black_box(planner.borrow_mut().plan(&m, start, goal).expect("path"));
                m
            },
            |m| {
                m.update(&changed).expect("update");
                black_box(planner.borrow_mut().plan(m, start, goal).expect("path"))
            },
            BatchSize::LargeInput,
        )
    });
    let mut planner = planner.into_inner();
    c.bench_function("full_rebuild_and_replan_10x10m_2.5cm", |b| {
        b.iter(|| {
            let m = CostMap::new(&changed, &params).expect("cost map");
            black_box(planner.plan(&m, start, goal).expect("path"))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
