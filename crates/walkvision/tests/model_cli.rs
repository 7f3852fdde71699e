//! `walkvision model inspect`: the loader's warnings go to standard error and into the
//! output; `--strict` refuses the file naming the link.

use std::path::PathBuf;
use std::process::Command;

fn exe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_walkvision"))
}

/// A URDF with a triangle-inequality violation (link 'bad') and a revolute joint without
/// `<limit>` (joint 'free').
fn urdf() -> PathBuf {
    let d = std::env::temp_dir().join(format!("wv-model-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("r.urdf");
    std::fs::write(
        &p,
        r#"<robot name="r">
      <link name="base"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
      <link name="bad"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.3"/></inertial></link>
      <joint name="free" type="revolute"><parent link="base"/><child link="bad"/><axis xyz="0 1 0"/></joint>
    </robot>"#,
    )
    .unwrap();
    p
}

#[test]
fn inspect_lists_warnings_and_strict_refuses() {
    let p = urdf();
    let out = exe()
        .args(["model", "inspect"])
        .arg(&p)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("warning: ")
            && stderr.contains("link 'bad': inertia tensor violates the triangle inequality"),
        "{stderr}"
    );
    assert!(
        stderr.contains("joint 'free': revolute joint has no <limit>"),
        "{stderr}"
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let w = doc["warnings"].as_array().unwrap();
    assert_eq!(w.len(), 2);
    assert_eq!(w[0]["element"], "link 'bad'");
    assert_eq!(w[1]["element"], "joint 'free'");
    // The text output lists them too.
    let out = exe().args(["model", "inspect"]).arg(&p).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("warnings   2"), "{text}");
    assert!(
        text.contains("link 'bad': inertia tensor violates"),
        "{text}"
    );
    // --strict refuses, naming the link.
    let out = exe()
        .args(["model", "inspect", "--strict"])
        .arg(&p)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("link 'bad': inertia tensor violates the triangle inequality")
            && stderr.contains("refused under strict loading"),
        "{stderr}"
    );
}
