//! `walkvision`: the command line of the walkvision humanoid autonomy stack.
//!
//! Each subcommand lives in its own module (`cmd_*.rs`) with an `Args` struct and a
//! `run(args) -> anyhow::Result<()>` entry point.

use clap::{Parser, Subcommand};

mod cmd_map;
mod cmd_model;
mod cmd_plan;
mod cmd_run;
mod cmd_serve;
mod cmd_sim;
mod cmd_sim_render;
mod cmd_slam;
mod cmd_slam_record;
mod cmd_step_over;
mod cmd_vision;
mod cmd_walk;
mod grasp_report;
mod nav_report;
mod paths;
mod plot;
mod slam_audit;
mod trajectory_csv;
mod tum;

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
    /// MonoSLAM on a TUM RGB-D-style dataset, with the generator's motion as control input.
    Slam(Box<cmd_slam::Args>),
    /// Plan footsteps on an occupancy map (A*, smoothing, the generator's step limits).
    Plan(cmd_plan::Args),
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
        Command::Slam(a) => cmd_slam::run(*a),
        Command::Plan(a) => cmd_plan::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes, `: `-separated, each cause once: a cause whose text the
/// message already ends with (an error that prints its source) is not repeated.
fn error_chain(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !msg.ends_with(&c) {
            msg.push_str(": ");
            msg.push_str(&c);
        }
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    /// An error that prints its source, as the workspace's error enums do.
    #[derive(Debug)]
    struct Wrapping(std::io::Error);

    impl std::fmt::Display for Wrapping {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "scenes/x.toml: {}", self.0)
        }
    }

    impl std::error::Error for Wrapping {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn each_cause_is_printed_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(Wrapping(io)).context("loading the scene");
        assert_eq!(
            error_chain(&e),
            "loading the scene: scenes/x.toml: No such file"
        );
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_chain(&plain), "outer: inner");
    }
}
