//! `walkvision`: the command line of the walkvision humanoid autonomy stack.
//!
//! Each subcommand lives in its own module (`cmd_*.rs`) with an `Args` struct and a
//! `run(args) -> anyhow::Result<()>` entry point.

use clap::{Parser, Subcommand};

mod cmd_model;
mod plot;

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
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model(a) => cmd_model::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
