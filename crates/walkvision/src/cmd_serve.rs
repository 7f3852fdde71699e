//! `walkvision serve KIND`: runs one component as its own process, on the real clock,
//! talking over Zenoh (`walkvision/<robot>/<topic>`, see docs/protocol.md). SIGINT
//! (Ctrl-C) or SIGTERM stops it cleanly: the MCAP file is finalised and the report printed.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use runtime::components::{KINDS, build_component};
use runtime::node::{NodeOptions, ZenohOptions, run_node};

/// Arguments of `walkvision serve`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Component kind.
    #[arg(value_parser = clap::builder::PossibleValuesParser::new(KINDS))]
    pub kind: String,
    /// Component configuration (TOML: the component's config table; an optional `[zenoh]`
    /// table holds connection options and credentials, overridden by the flags below).
    /// File paths in it (`scene`) are relative to the file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Robot name: the `<robot>` chunk of every key expression.
    #[arg(long, default_value = "hrp2")]
    pub robot: String,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Enable Zenoh multicast scouting (off by default).
    #[arg(long)]
    pub multicast_scouting: bool,
    /// Zenoh mode: peer or client.
    #[arg(long)]
    pub mode: Option<String>,
    /// User name for Zenoh user/password authentication.
    #[arg(long)]
    pub user: Option<String>,
    /// Password for Zenoh user/password authentication (prefer the config file).
    #[arg(long)]
    pub password: Option<String>,
    /// File of `user:password` lines accepted from connecting peers.
    #[arg(long)]
    pub dictionary_file: Option<String>,
    /// Full Zenoh JSON5 configuration file (TLS, ...); the options above apply on top.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Stop after this many seconds (default: run until killed).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Record the node's topics to this MCAP file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Write the final report (JSON) to this file (it is always printed on stdout).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Sleep to each deadline minus this many microseconds, then busy-wait (cuts wake-up
    /// jitter at the price of CPU; see the README's runtime figures).
    #[arg(long, default_value_t = 0)]
    pub spin_us: u64,
    /// Run under the Linux SCHED_FIFO policy at this priority (1-99; needs CAP_SYS_NICE):
    /// keeps the control loop on time on a loaded machine.
    #[arg(long)]
    pub rt_priority: Option<u8>,
    /// Fall at most this many ms behind the schedule (catching up at up to twice the
    /// rate) before dropping the missed ticks.
    #[arg(long, default_value_t = 100)]
    pub max_lag_ms: u64,
}

/// Splits a config file into the component table and the `[zenoh]` options.
fn read_config(path: Option<&PathBuf>) -> anyhow::Result<(toml::Value, ZenohOptions)> {
    let Some(path) = path else {
        return Ok((
            toml::Value::Table(Default::default()),
            ZenohOptions::default(),
        ));
    };
    let file = crate::paths::read(path)?;
    let mut value: toml::Value = toml::Value::Table(
        toml::from_str(&file.text).with_context(|| format!("parsing {}", file.name()))?,
    );
    // file paths in the configuration (`scene`) are relative to it
    runtime::scenario::resolve_config_paths(&mut value, &file);
    let toml::Value::Table(mut table) = value else {
        anyhow::bail!("{}: not a table", file.name());
    };
    let zenoh = match table.remove("zenoh") {
        Some(v) => v
            .try_into()
            .with_context(|| format!("[zenoh] table of {}", path.display()))?,
        None => ZenohOptions::default(),
    };
    Ok((toml::Value::Table(table), zenoh))
}

/// Run `walkvision serve`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (config, mut zenoh) = read_config(args.config.as_ref())?;
    if !args.connect.is_empty() {
        zenoh.connect = args.connect.clone();
    }
    if !args.listen.is_empty() {
        zenoh.listen = args.listen.clone();
    }
    if args.multicast_scouting {
        zenoh.multicast_scouting = true;
    }
    if let Some(m) = &args.mode {
        zenoh.mode = m.clone();
    }
    if args.user.is_some() {
        zenoh.user = args.user.clone();
    }
    if args.password.is_some() {
        zenoh.password = args.password.clone();
    }
    if args.dictionary_file.is_some() {
        zenoh.dictionary_file = args.dictionary_file.clone();
    }
    if args.zenoh_config.is_some() {
        zenoh.config_file = args.zenoh_config.clone();
    }
    let task = build_component(&args.kind, config)
        .with_context(|| format!("building component {}", args.kind))?;
    let mut opts = NodeOptions::new(&args.robot);
    opts.zenoh = zenoh;
    opts.record = args.record.clone();
    opts.spin = Duration::from_micros(args.spin_us);
    opts.rt_priority = args.rt_priority;
    opts.max_lag = Duration::from_millis(args.max_lag_ms);
    runtime::node::stop_on_interrupt(opts.stop.clone())?;
    if let Some(d) = args.duration {
        anyhow::ensure!(d.is_finite() && d > 0.0, "--duration {d} must be > 0");
        opts.duration = Some(Duration::from_secs_f64(d));
    }
    let report = run_node(task, &opts).with_context(|| format!("serving {}", args.kind))?;
    if report.interrupted {
        eprintln!(
            "[{}] interrupted: stopped after {:.1} s{}",
            report.component,
            report.wall_s,
            match &args.record {
                Some(p) => format!(", log {} finalised", p.display()),
                None => String::new(),
            }
        );
    }
    let json = serde_json::to_string(&report)?;
    if let Some(p) = &args.report {
        std::fs::write(p, &json).with_context(|| format!("writing {}", p.display()))?;
    }
    println!("{json}");
    Ok(())
}
