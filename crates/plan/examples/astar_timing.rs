//! Wall-clock and CPU time of A* and of replanning after a map change on the benchmark's
//! 10 x 10 m map at 2.5 cm (one thread; on a loaded machine criterion's wall-clock figures
//! include the time other processes hold the core, the CPU time does not).
//!
//! `cargo run --release -p walkvision-plan --example astar_timing [N]`

use plan::{CostMap, PlanParams, Planner};

#[path = "../benches/astar.rs"]
#[allow(dead_code)]
mod bench;

#[path = "../../world/examples/cpu_time/mod.rs"]
mod cpu_time;
use cpu_time::{baseline_ms, cpu_seconds, median_min_ms, thread_cpu_seconds};

fn main() -> Result<(), plan::PlanError> {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|x| x.parse().ok())
        .unwrap_or(200);
    let grid = bench::room();
    let changed = bench::changed(&grid);
    let map = CostMap::new(&grid, &PlanParams::default())?;
    let mut planner = Planner::new();
    let (start, goal) = bench::QUERY;
    let (t0, c0) = (std::time::Instant::now(), cpu_seconds());
    for _ in 0..n {
        std::hint::black_box(planner.plan(&map, start, goal)?);
    }
    let wall = t0.elapsed().as_secs_f64() / n as f64 * 1e3;
    let cpu = (cpu_seconds() - c0) / n as f64 * 1e3;
    println!("A*: wall {wall:.2} ms, CPU {cpu:.2} ms per query");
    // Thread CPU time of batches of 10 queries (the clock advances by scheduler ticks): the
    // median and the minimum are less disturbed by other processes than the mean.
    let mut each: Vec<f64> = (0..n.div_ceil(10))
        .map(|_| {
            let c0 = thread_cpu_seconds();
            for _ in 0..10 {
                std::hint::black_box(planner.plan(&map, start, goal).map(|p| p.cost).ok());
            }
            (thread_cpu_seconds() - c0) / 10.0
        })
        .collect();
    let (med, min) = median_min_ms(&mut each);
    println!("A*: thread CPU median {med:.2} ms, min {min:.2} ms per query (batches of 10)");
    // Replanning as the planner component does it: the planner has planned on the map
    // before the change (untimed), then the map is updated and A* runs again. Each replan
    // timed on its own by the wall clock (the thread CPU clock advances by scheduler ticks
    // here); median and minimum.
    let copies = n.min(40);
    let mut maps = vec![map.clone(); copies];
    let (mut up, mut total) = (Vec::new(), Vec::new());
    for m in &mut maps {
        std::hint::black_box(planner.plan(&map, start, goal)?);
        let c0 = std::time::Instant::now();
        m.update(&changed)?;
        let c1 = c0.elapsed().as_secs_f64();
        std::hint::black_box(planner.plan(m, start, goal)?);
        let c2 = c0.elapsed().as_secs_f64();
        up.push(c1);
        total.push(c2);
    }
    let (um, un) = median_min_ms(&mut up);
    let (tm, tn) = median_min_ms(&mut total);
    println!(
        "replan, wall: update median {um:.2} ms, min {un:.2} ms; update + A* median {tm:.2} ms, \
         min {tn:.2} ms"
    );
    println!(
        "host baseline (fixed 20 M-step integer loop, thread CPU): {:.2} ms",
        baseline_ms()
    );
    Ok(())
}
