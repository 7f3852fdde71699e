//! The binary works outside the source tree: from an empty working directory the
//! built-in robot, scenes and scenarios are used; files named by the user are relative to
//! the working directory, paths inside a file relative to that file; `WALKVISION_DATA`
//! names a data directory; a missing file is named once in the error.
//!
//! (The test cannot hide the checkout from the binary; that no code path reads the source
//! tree at run time is what `assets` guarantees: the data is compiled in, and no
//! `CARGO_MANIFEST_DIR` is read outside tests and benches.)

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn empty_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wv-anywhere-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The binary, run in `dir`, without a data directory.
fn run_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_walkvision"))
        .current_dir(dir)
        .env_remove("WALKVISION_DATA")
        .args(args)
        .output()
        .unwrap()
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn walk_run_and_sim_work_in_an_empty_directory() {
    let d = empty_dir("defaults");
    let text = ok(&run_in(&d, &["walk", "--no-plots"]));
    assert!(text.contains("builtin:robots/hrp2/hrp2.urdf"), "{text}");
    assert!(d.join("out/walk/trajectory.csv").is_file());
    ok(&run_in(&d, &["run", "--quiet", "--duration", "1.0"]));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("out/run/summary.json")).unwrap())
            .unwrap();
    assert_eq!(s["scenario"], "walk");
    assert_eq!(s["final_q"].as_array().unwrap().len(), 37);
    ok(&run_in(&d, &["sim", "--no-plots", "--duration", "0.3"]));
    assert!(d.join("out/sim/summary.json").is_file());
    // a built-in file named explicitly, and another built-in scenario by its name
    ok(&run_in(
        &d,
        &[
            "run",
            "builtin:scenarios/walk_nominal.toml",
            "--quiet",
            "--duration",
            "0.2",
            "--out",
            "nominal",
        ],
    ));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn user_files_are_relative_to_the_working_directory_and_to_themselves() {
    let d = empty_dir("user");
    let mine = d.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    // a scene of the user's, next to their scenario, naming the built-in robot explicitly
    let scene = assets::builtin("scenes/empty_room.toml")
        .unwrap()
        .replace("../robots/hrp2/", "builtin:robots/hrp2/")
        .replace("name = \"empty_room\"", "name = \"my_room\"");
    std::fs::write(mine.join("room.toml"), scene).unwrap();
    let scenario = assets::builtin("scenarios/walk.toml")
        .unwrap()
        .replace("../scenes/empty_room.toml", "room.toml")
        .replace("name = \"walk\"", "name = \"my_walk\"");
    std::fs::write(mine.join("scn.toml"), scenario).unwrap();
    // run from `d`: `mine/scn.toml` is relative to the working directory, `room.toml`
    // relative to the scenario (there is no room.toml in `d`)
    ok(&run_in(
        &d,
        &["run", "mine/scn.toml", "--quiet", "--duration", "0.2"],
    ));
    let s = std::fs::read_to_string(d.join("out/run/summary.json")).unwrap();
    assert!(s.contains("\"my_walk\""), "{s}");
    // the same scene through `sim --scene`
    ok(&run_in(
        &d,
        &[
            "sim",
            "--scene",
            "mine/room.toml",
            "--no-plots",
            "--duration",
            "0.2",
        ],
    ));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn the_data_directory_comes_before_the_built_in_files() {
    let d = empty_dir("data");
    let data = d.join("data");
    std::fs::create_dir_all(data.join("scenarios")).unwrap();
    let scenario = assets::builtin("scenarios/walk.toml")
        .unwrap()
        .replace("name = \"walk\"", "name = \"from_data_dir\"")
        .replace(
            "../scenes/empty_room.toml",
            "builtin:scenes/empty_room.toml",
        );
    std::fs::write(data.join("scenarios/walk.toml"), scenario).unwrap();
    let work = d.join("work");
    std::fs::create_dir_all(&work).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_walkvision"))
        .current_dir(&work)
        .env("WALKVISION_DATA", &data)
        .args(["run", "--quiet", "--duration", "0.2"])
        .output()
        .unwrap();
    let text = ok(&out);
    assert!(text.contains("scenario from_data_dir"), "{text}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_missing_file_is_named_once() {
    let d = empty_dir("missing");
    for args in [
        &["run", "no_such_scenario.toml"][..],
        &["sim", "--scene", "no_such_scenario.toml"][..],
        &["walk", "--urdf", "no_such_scenario.toml"][..],
        &["walk", "--steps", "no_such_scenario.toml"][..],
    ] {
        let out = run_in(&d, args);
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            err.matches("no_such_scenario.toml").count(),
            1,
            "{args:?}: {err}"
        );
        assert!(err.contains("no such file"), "{args:?}: {err}");
        assert!(err.matches("os error").count() <= 1, "{args:?}: {err}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}
