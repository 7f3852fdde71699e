//! `walkvision`: the command line of the walkvision humanoid autonomy stack.
//!
//! Each subcommand lives in its own module (`cmd_*.rs`) with an `Args` struct and a
//! `run(args) -> anyhow::Result<()>` entry point.

use clap::{Parser, Subcommand};

mod cmd_map;
mod cmd_model;
mod cmd_run;
mod cmd_serve;
mod cmd_sim;
mod cmd_sim_render;
mod cmd_step_over;
mod cmd_vision;
mod cmd_walk;
mod paths;
mod plot;
mod trajectory_csv;

/// walkvision: walking, vision, mapping, planning and acting for an HRP-2-class humanoid.
#[derive(Parser, Debug)]
#[command(name = "walkvision", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Inspect and evaluate robot models (URDF).
    Model(cmd_model::Args),
    /// Generate a walking pattern (two-stage ZMP preview control) and its plots.
    Walk(cmd_walk::Args),
    /// Run the simulator: the robot in a scene, walking with the stabilizer.
    Sim(cmd_sim::Args),
    /// Plan and execute stepping over an obstacle.
    StepOver(cmd_step_over::Args),
    /// Run a scenario end to end (in one process by default).
    Run(cmd_run::Args),
    /// Low-level vision on image files: disparity, edges, colour blobs and the ball.
    Vision(cmd_vision::Args),
    /// Build occupancy maps from depth frames and inspect OctoMap `.bt` files.
    Map(cmd_map::Args),
    /// Serve one component over Zenoh.
    Serve(Box<cmd_serve::Args>),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model(a) => cmd_model::run(a),
        Command::Walk(a) => cmd_walk::run(a),
        Command::Sim(a) => cmd_sim::run(a),
        Command::StepOver(a) => cmd_step_over::run(a),
        Command::Run(a) => cmd_run::run(a),
        Command::Serve(a) => cmd_serve::run(*a),
        Command::Vision(a) => cmd_vision::run(a),
        Command::Map(a) => cmd_map::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
