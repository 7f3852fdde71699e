//! The `walkvision sim` command built stand-alone (the same source as the binary's
//! `cmd_sim.rs`), so that it can be run and checked from this crate:
//! `cargo run --release -p walkvision-stabilizer --example sim_cli -- --out out/sim`.

#[path = "../../walkvision/src/cmd_sim.rs"]
mod cmd_sim;
#[allow(dead_code, clippy::all)]
#[path = "../../walkvision/src/plot.rs"]
mod plot;

use clap::Parser;

/// Simulate a walk.
#[derive(Parser, Debug)]
struct Cli {
    #[command(flatten)]
    args: cmd_sim::Args,
}

fn main() -> anyhow::Result<()> {
    cmd_sim::run(Cli::parse().args)
}
