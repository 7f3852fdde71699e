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
use cpu_time::cpu_seconds;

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
    // Replanning: the map before the change (copies made untimed, ~3.5 MB each), update, A*.
    let copies = n.min(40);
    let mut maps = vec![map; copies];
    let (t0, c0) = (std::time::Instant::now(), cpu_seconds());
    for m in &mut maps {
        m.update(&changed)?;
        std::hint::black_box(planner.plan(m, start, goal)?);
    }
    let wall = t0.elapsed().as_secs_f64() / copies as f64 * 1e3;
    let cpu = (cpu_seconds() - c0) / copies as f64 * 1e3;
    println!("update + A*: wall {wall:.2} ms, CPU {cpu:.2} ms per replan");
    Ok(())
}
