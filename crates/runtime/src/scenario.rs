//! Scenarios as data: a TOML file naming the robot, the seed, the duration and the
//! components (kind + typed configuration table). The same file runs in-process
//! ([`run_in_process`]) or distributed (one `walkvision serve KIND` process per component).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::components::build_component;
use crate::error::{Result, RuntimeError};
use crate::inprocess::InProcess;
use crate::node::ZenohOptions;

fn default_robot() -> String {
    "hrp2".into()
}

/// One component of a scenario.
#[derive(Deserialize, Serialize, Clone, Debug)]
#[serde(deny_unknown_fields)]
pub struct ComponentEntry {
    /// Kind, one of [`crate::components::KINDS`].
    pub kind: String,
    /// Its configuration table (typed and checked by the component).
    #[serde(default = "empty_table")]
    pub config: toml::Value,
}

fn empty_table() -> toml::Value {
    toml::Value::Table(toml::map::Map::new())
}

/// Distributed-mode settings of a scenario.
#[derive(Deserialize, Serialize, Clone, Debug, Default)]
#[serde(deny_unknown_fields, default)]
pub struct DistributedConfig {
    /// TCP port the first component (the robot) listens on, on 127.0.0.1; the others
    /// connect to it. 0 = pick a free port.
    pub port: u16,
    /// Extra Zenoh options applied to every process (credentials, scouting).
    pub zenoh: ZenohOptions,
    /// Extra seconds the robot runs before and after the others.
    pub margin_s: f64,
    /// Run the robot and the motion generator under `SCHED_FIFO` at this priority
    /// (`walkvision serve --rt-priority`; needs CAP_SYS_NICE, else a warning).
    pub rt_priority: Option<u8>,
}

/// A scenario file.
#[derive(Deserialize, Serialize, Clone, Debug)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name.
    pub name: String,
    /// Robot name (`<robot>` of the key expressions). Default `"hrp2"`.
    #[serde(default = "default_robot")]
    pub robot: String,
    /// Seed; given to every component whose configuration has no `seed` of its own and
    /// whose kind takes one (the robot).
    #[serde(default)]
    pub seed: u64,
    /// Simulated duration (s).
    pub duration_s: f64,
    /// Components, in tick order (the robot first).
    #[serde(default, rename = "component")]
    pub components: Vec<ComponentEntry>,
    /// Distributed-mode settings.
    #[serde(default)]
    pub distributed: DistributedConfig,
    /// A seeded room ([`crate::room`]): generated from the scenario seed at the start of an
    /// in-process run and given to every component whose `scene` is the room's base scene.
    #[serde(default)]
    pub room: Option<crate::room::RoomSpec>,
    /// A seeded pendulum ([`crate::pendulum`]): the base scene's hung ball started on the
    /// swing of the scenario seed, at the start of an in-process run, for every component
    /// whose `scene` is the base scene.
    #[serde(default)]
    pub pendulum: Option<crate::pendulum::PendulumSpec>,
}

const SEEDED_KINDS: &[&str] = &["robot", "sim-robot"];

/// Keys of component configurations whose string values are file paths (relative to the
/// scenario file in a scenario read by [`Scenario::from_file`]).
pub const PATH_KEYS: &[&str] = &["scene"];

/// Rewrites the file paths of a component configuration read from `file` (the values of
/// the keys in [`PATH_KEYS`], at any depth), which are relative to `file`, into paths that
/// resolve from any working directory: absolute for a file on disk, `builtin:NAME` inside
/// a built-in file.
pub fn resolve_config_paths(config: &mut toml::Value, file: &assets::DataFile) {
    match config {
        toml::Value::Table(t) => {
            for (k, v) in t.iter_mut() {
                match v {
                    toml::Value::String(p) if PATH_KEYS.contains(&k.as_str()) => {
                        let mut q = file.join(Path::new(p.as_str()));
                        if q.is_relative()
                            && !p.starts_with(assets::BUILTIN_PREFIX)
                            && !matches!(file.origin, assets::Origin::Builtin(_))
                            && let Ok(cwd) = std::env::current_dir()
                        {
                            q = assets::normalise(&cwd.join(q));
                        }
                        *p = q.display().to_string();
                    }
                    other => resolve_config_paths(other, file),
                }
            }
        }
        toml::Value::Array(a) => a.iter_mut().for_each(|v| resolve_config_paths(v, file)),
        _ => {}
    }
}

fn replace_scene(v: &mut toml::Value, old: &str, new: &str) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t.iter_mut() {
                match x {
                    toml::Value::String(p) if k == "scene" && p == old => *p = new.to_owned(),
                    other => replace_scene(other, old, new),
                }
            }
        }
        toml::Value::Array(a) => a.iter_mut().for_each(|x| replace_scene(x, old, new)),
        _ => {}
    }
}

impl Scenario {
    /// Parses a scenario from TOML text; `what` names the source in errors.
    pub fn from_toml_str(text: &str, what: &str) -> Result<Self> {
        let s: Scenario = toml::from_str(text).map_err(|e| RuntimeError::Config {
            what: what.to_owned(),
            reason: e.to_string(),
        })?;
        if !(s.duration_s.is_finite() && s.duration_s > 0.0) {
            return Err(RuntimeError::Config {
                what: what.to_owned(),
                reason: format!("duration_s {} must be > 0", s.duration_s),
            });
        }
        if s.components.is_empty() {
            return Err(RuntimeError::Config {
                what: what.to_owned(),
                reason: "no [[component]]".into(),
            });
        }
        Ok(s)
    }

    /// Reads and parses a scenario file, found by [`assets::read`] (a path on disk, else
    /// in the data directory of `WALKVISION_DATA`, else the built-in scenario of that name,
    /// e.g. `scenarios/walk.toml`). The file paths of the component configurations (the
    /// values of the keys in [`PATH_KEYS`], at any depth) are relative to the scenario
    /// file; they are rewritten to paths that resolve from any working directory (a
    /// built-in scenario's scene is the built-in scene), so the configurations can be
    /// handed on as they are (to the `walkvision serve` processes of a distributed run).
    pub fn from_file(path: &Path) -> Result<Self> {
        let file = assets::read(path)?;
        let mut s = Self::from_toml_str(&file.text, &file.name())?;
        for c in &mut s.components {
            resolve_config_paths(&mut c.config, &file);
        }
        let resolve = |scene: &mut String| {
            let mut v = toml::Value::Table(toml::map::Map::from_iter([(
                "scene".to_owned(),
                toml::Value::String(scene.clone()),
            )]));
            resolve_config_paths(&mut v, &file);
            if let Some(p) = v.get("scene").and_then(|p| p.as_str()) {
                *scene = p.to_owned();
            }
        };
        if let Some(r) = s.room.as_mut() {
            resolve(&mut r.scene);
        }
        if let Some(p) = s.pendulum.as_mut() {
            resolve(&mut p.scene);
        }
        Ok(s)
    }

    /// With a `[room]`: generates the room of the scenario seed, writes it to
    /// `dir/room.toml` and returns the scenario whose components read it instead of the
    /// base scene. Without one, the scenario as it is.
    ///
    /// With a `[pendulum]` likewise: the base scene with its hung ball on the seeded swing,
    /// written to `dir/pendulum.toml`.
    pub fn with_generated_room(&self, dir: &Path) -> Result<Scenario> {
        let mut out = self.clone();
        if let Some(spec) = &self.pendulum {
            let path = crate::pendulum::write(spec, dir, self.seed)?;
            out.pendulum = None;
            out.replace_scene_everywhere(&spec.scene, path);
        }
        let Some(spec) = &self.room else {
            return Ok(out);
        };
        let file = assets::read(Path::new(&spec.scene))?;
        let text = crate::room::generate(spec, &file.text, &file, self.seed)?;
        let path = dir.join("room.toml");
        std::fs::write(&path, text).map_err(|source| RuntimeError::Io {
            path: path.display().to_string(),
            source,
        })?;
        out.room = None;
        out.replace_scene_everywhere(&spec.scene, path);
        Ok(out)
    }

    /// Every component `scene` equal to `old` replaced by `path` (made absolute).
    fn replace_scene_everywhere(&mut self, old: &str, path: PathBuf) {
        let path = if path.is_relative() {
            std::env::current_dir()
                .map(|c| assets::normalise(&c.join(&path)))
                .unwrap_or(path)
        } else {
            path
        };
        let new = path.display().to_string();
        for c in &mut self.components {
            replace_scene(&mut c.config, old, &new);
        }
    }

    /// The configuration table of component `i`, with the scenario seed filled in.
    pub fn component_config(&self, i: usize) -> toml::Value {
        let e = &self.components[i];
        let mut c = e.config.clone();
        if SEEDED_KINDS.contains(&e.kind.as_str())
            && let toml::Value::Table(t) = &mut c
            && !t.contains_key("seed")
        {
            t.insert("seed".into(), toml::Value::Integer(self.seed as i64));
        }
        c
    }
}

/// What an in-process run produced.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// Simulated time (s).
    pub sim_s: f64,
    /// Wall time (s).
    pub wall_s: f64,
    /// Simulated / wall time.
    pub realtime_factor: f64,
    /// Messages routed per topic.
    pub messages: Vec<(String, u64)>,
    /// Per-component summaries.
    pub components: Vec<(String, serde_json::Value)>,
    /// First robot configuration `q` published (after the first 10 ms slice), if a robot
    /// ran.
    #[serde(default)]
    pub initial_q: Vec<f64>,
    /// Last robot configuration `q`, if a robot ran.
    pub final_q: Vec<f64>,
    /// Whether the robot reported a fall.
    pub fallen: bool,
    /// MCAP log, if written.
    pub mcap: Option<PathBuf>,
    /// Stopped early by the stop flag (SIGINT); the log is complete up to `sim_s`.
    #[serde(default)]
    pub interrupted: bool,
}

/// Builds the in-process scheduler of `scenario`.
pub fn build_in_process(scenario: &Scenario) -> Result<InProcess> {
    let mut sched = InProcess::new(&scenario.robot);
    for (i, e) in scenario.components.iter().enumerate() {
        sched.add(build_component(&e.kind, scenario.component_config(i))?)?;
    }
    Ok(sched)
}

/// Runs `scenario` in-process; writes `DIR/<name>.mcap` and `DIR/summary.json` when
/// `out_dir` is given. `progress(sim_s)` is called every 10 ms of simulated time.
pub fn run_in_process(
    scenario: &Scenario,
    out_dir: Option<&Path>,
    progress: impl FnMut(f64),
) -> Result<RunSummary> {
    run_in_process_until(scenario, out_dir, progress, &AtomicBool::new(false))
}

/// [`run_in_process`] that also ends (cleanly: components stopped, log finalised, summary
/// written) as soon as `stop` is set, e.g. by SIGINT ([`crate::node::stop_on_interrupt`]).
pub fn run_in_process_until(
    scenario: &Scenario,
    out_dir: Option<&Path>,
    mut progress: impl FnMut(f64),
    stop: &AtomicBool,
) -> Result<RunSummary> {
    let generated;
    let scenario = if scenario.room.is_some() || scenario.pendulum.is_some() {
        let dir = match out_dir {
            Some(d) => d.to_path_buf(),
            None => std::env::temp_dir().join(format!("walkvision-room-{}", std::process::id())),
        };
        std::fs::create_dir_all(&dir).map_err(|source| RuntimeError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        generated = scenario.with_generated_room(&dir)?;
        &generated
    } else {
        scenario
    };
    let mut sched = build_in_process(scenario)?;
    if let Some(d) = out_dir {
        sched.record_to(&d.join(format!("{}.mcap", scenario.name)))?;
    }
    let t0 = Instant::now();
    let end_ns = (scenario.duration_s * 1e9).round() as u64;
    sched.start()?;
    let robot_name = scenario
        .components
        .iter()
        .enumerate()
        .find(|(_, c)| SEEDED_KINDS.contains(&c.kind.as_str()))
        .and_then(|(i, _)| {
            scenario
                .component_config(i)
                .get("name")
                .and_then(|v| v.as_str().map(str::to_owned))
                .or_else(|| Some("robot".to_owned()))
        });
    let robot_q = |sched: &InProcess| -> Vec<f64> {
        robot_name
            .as_deref()
            .and_then(|n| sched.io(n))
            .map(|io| io.outbox.state.msg().q.clone())
            .unwrap_or_default()
    };
    // In 10 ms slices of simulated time, checking the stop flag between them.
    let slice_ns = 10_000_000u64;
    let mut interrupted = false;
    let mut initial_q = Vec::new();
    while sched.now_ns() < end_ns {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let next = (sched.now_ns() / slice_ns + 1) * slice_ns;
        sched.run_until(next.min(end_ns), slice_ns, |t| progress(t as f64 * 1e-9))?;
        if initial_q.is_empty() {
            initial_q = robot_q(&sched);
        }
    }
    let (final_q, fallen) = robot_name
        .as_deref()
        .and_then(|n| sched.io(n))
        .map(|io| {
            let s = io.outbox.state.msg();
            (s.q.clone(), s.fallen)
        })
        .unwrap_or_default();
    let names = sched.names();
    let components = names
        .iter()
        .map(|n| (n.clone(), sched.summary(n).unwrap_or_default()))
        .collect();
    let messages = sched
        .routed()
        .into_iter()
        .filter(|(_, n)| *n > 0)
        .map(|(t, n)| (t.name().to_owned(), n))
        .collect();
    let sim_s = sched.now_ns() as f64 * 1e-9;
    let mcap = sched.stop()?;
    let wall_s = t0.elapsed().as_secs_f64();
    let summary = RunSummary {
        scenario: scenario.name.clone(),
        sim_s,
        wall_s,
        realtime_factor: sim_s / wall_s.max(1e-9),
        messages,
        components,
        initial_q,
        final_q,
        fallen,
        mcap,
        interrupted,
    };
    if let Some(d) = out_dir {
        let p = d.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
        std::fs::write(&p, text).map_err(|source| RuntimeError::Io {
            path: p.display().to_string(),
            source,
        })?;
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene_of(s: &Scenario, i: usize, table: &str) -> String {
        s.components[i].config[table]["scene"]
            .as_str()
            .unwrap()
            .to_owned()
    }

    #[test]
    fn scene_paths_are_relative_to_the_scenario_file() {
        // the built-in scenario names the built-in scene
        let s = Scenario::from_file(Path::new("builtin:scenarios/walk.toml")).unwrap();
        assert_eq!(scene_of(&s, 0, "backend"), "builtin:scenes/empty_room.toml");
        assert_eq!(scene_of(&s, 1, "engine"), "builtin:scenes/empty_room.toml");
        // a scenario on disk: its scene joined to its directory, made absolute
        let d = std::env::temp_dir().join(format!("wv-scenario-{}", std::process::id()));
        std::fs::create_dir_all(d.join("sub")).unwrap();
        let text = assets::builtin("scenarios/walk.toml")
            .unwrap()
            .replacen("../scenes/empty_room.toml", "sub/room.toml", 1)
            .replacen("../scenes/empty_room.toml", "/abs/room.toml", 1);
        let f = d.join("s.toml");
        std::fs::write(&f, text).unwrap();
        let s = Scenario::from_file(&f).unwrap();
        assert_eq!(
            scene_of(&s, 0, "backend"),
            d.join("sub/room.toml").display().to_string()
        );
        assert_eq!(scene_of(&s, 1, "engine"), "/abs/room.toml");
        std::fs::remove_dir_all(&d).unwrap();
        // a missing scenario: the error names it once
        let e = Scenario::from_file(Path::new("no/such.toml")).unwrap_err();
        assert_eq!(e.to_string().matches("no/such.toml").count(), 1, "{e}");
    }
}
