//! The built-in data files of walkvision (the HRP-2 robot, the scenes, the scenarios) and
//! the one rule by which every subcommand and library finds a data file by name.
//!
//! The default robot (`robots/hrp2/*`), the scenes (`scenes/*`) and the scenarios
//! (`scenarios/*`) of the source tree are compiled into the binary, so the defaults work
//! from any directory and in an installed binary (nothing is looked up in the source tree
//! at run time). A name resolves as follows ([`Search::read`]):
//!
//! 1. `builtin:NAME` is the built-in file `NAME` (e.g. `builtin:scenes/empty_room.toml`),
//!    and nothing else;
//! 2. any other path that exists is read from the file system (a relative path relative
//!    to the working directory);
//! 3. a relative path that does not exist is looked up in the data directory named by the
//!    environment variable [`DATA_DIR_ENV`] (`WALKVISION_DATA`), when it is set;
//! 4. then among the built-in files, by its normalised relative name
//!    (`scenarios/walk.toml`, `./scenes/../scenes/empty_room.toml`).
//!
//! A path written inside a file (a scenario's scene, a scene's robot URDF) is relative to
//! that file ([`DataFile::join`]): inside a file on disk it is joined to the file's
//! directory; inside a built-in file it stays inside the built-in set, so the built-in
//! scene's `../robots/hrp2/hrp2.urdf` is `builtin:robots/hrp2/hrp2.urdf`.
//!
//! Errors name the file once and say where it was looked for.

use std::borrow::Cow;
use std::path::{Component, Path, PathBuf};

use thiserror::Error;

/// Prefix of the names of built-in files (`builtin:scenes/empty_room.toml`).
pub const BUILTIN_PREFIX: &str = "builtin:";

/// Environment variable naming a data directory searched for relative names that do not
/// exist in the working directory (before the built-in files).
pub const DATA_DIR_ENV: &str = "WALKVISION_DATA";

/// The built-in files: `(name relative to the source tree's root, contents)`.
static BUILTIN: &[(&str, &str)] = &[
    (
        "robots/hrp2/hrp2.urdf",
        include_str!("../../../robots/hrp2/hrp2.urdf"),
    ),
    (
        "robots/hrp2/half_sitting.toml",
        include_str!("../../../robots/hrp2/half_sitting.toml"),
    ),
    (
        "robots/hrp2/armature.toml",
        include_str!("../../../robots/hrp2/armature.toml"),
    ),
    (
        "robots/hrp2/README.md",
        include_str!("../../../robots/hrp2/README.md"),
    ),
    (
        "scenes/empty_room.toml",
        include_str!("../../../scenes/empty_room.toml"),
    ),
    (
        "scenes/furnished_room.toml",
        include_str!("../../../scenes/furnished_room.toml"),
    ),
    (
        "scenarios/slam_circle.toml",
        include_str!("../../../scenarios/slam_circle.toml"),
    ),
    (
        "scenarios/slam_out_and_back.toml",
        include_str!("../../../scenarios/slam_out_and_back.toml"),
    ),
    (
        "scenes/navigation_room.toml",
        include_str!("../../../scenes/navigation_room.toml"),
    ),
    (
        "scenes/grasp_room.toml",
        include_str!("../../../scenes/grasp_room.toml"),
    ),
    (
        "scenarios/grasp_ball.toml",
        include_str!("../../../scenarios/grasp_ball.toml"),
    ),
    (
        "scenarios/look_at_ball.toml",
        include_str!("../../../scenarios/look_at_ball.toml"),
    ),
    (
        "scenarios/navigate.toml",
        include_str!("../../../scenarios/navigate.toml"),
    ),
    (
        "scenarios/step_over_10x10.toml",
        include_str!("../../../scenarios/step_over_10x10.toml"),
    ),
    (
        "scenarios/step_over_10x11.toml",
        include_str!("../../../scenarios/step_over_10x11.toml"),
    ),
    (
        "scenarios/step_over_10x5.toml",
        include_str!("../../../scenarios/step_over_10x5.toml"),
    ),
    (
        "scenarios/step_over_15x5.toml",
        include_str!("../../../scenarios/step_over_15x5.toml"),
    ),
    (
        "scenarios/step_over_20x5.toml",
        include_str!("../../../scenarios/step_over_20x5.toml"),
    ),
    (
        "scenarios/walk.toml",
        include_str!("../../../scenarios/walk.toml"),
    ),
    (
        "scenarios/walk_lowered_waist.toml",
        include_str!("../../../scenarios/walk_lowered_waist.toml"),
    ),
    (
        "scenarios/walk_nominal.toml",
        include_str!("../../../scenarios/walk_nominal.toml"),
    ),
    (
        "scenarios/walk_sideways.toml",
        include_str!("../../../scenarios/walk_sideways.toml"),
    ),
    (
        "scenarios/walk_straight.toml",
        include_str!("../../../scenarios/walk_straight.toml"),
    ),
    (
        "scenarios/walk_test_gait.toml",
        include_str!("../../../scenarios/walk_test_gait.toml"),
    ),
    (
        "scenarios/walk_turn.toml",
        include_str!("../../../scenarios/walk_turn.toml"),
    ),
];

/// Why a data file could not be read.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum AssetError {
    /// No file of that name anywhere the name is looked for.
    #[error("{path}: no such file ({searched})")]
    NotFound {
        /// The name as given.
        path: String,
        /// Where it was looked for.
        searched: String,
    },
    /// The file exists but could not be read (permissions, not UTF-8, a directory...).
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's message.
        message: String,
    },
}

/// Where a data file came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Origin {
    /// A file of the file system, at this path.
    File(PathBuf),
    /// The built-in file of this (normalised) name.
    Builtin(&'static str),
}

/// A data file read by [`Search::read`].
#[derive(Clone, Debug)]
pub struct DataFile {
    /// Where it came from.
    pub origin: Origin,
    /// Its text.
    pub text: Cow<'static, str>,
}

impl DataFile {
    /// The name to show and to pass on: the path of a file, `builtin:NAME` of a built-in.
    pub fn name(&self) -> String {
        self.path().display().to_string()
    }

    /// The path that reads this same file again with [`read`] (`builtin:NAME` for a
    /// built-in file).
    pub fn path(&self) -> PathBuf {
        match &self.origin {
            Origin::File(p) => p.clone(),
            Origin::Builtin(n) => PathBuf::from(format!("{BUILTIN_PREFIX}{n}")),
        }
    }

    /// The path of `rel`, written inside this file: `rel` itself when absolute or
    /// `builtin:...`, else relative to this file (see the crate doc).
    pub fn join(&self, rel: &Path) -> PathBuf {
        join(&self.path(), rel)
    }
}

/// The path of `rel` written inside the file `base`: `rel` when it is absolute or a
/// `builtin:` name, else `rel` joined to `base`'s directory and normalised lexically
/// (inside the built-in set when `base` is built in).
pub fn join(base: &Path, rel: &Path) -> PathBuf {
    if rel.is_absolute() || builtin_name(rel).is_some() {
        return rel.to_path_buf();
    }
    if let Some(b) = builtin_name(base) {
        let dir = Path::new(b).parent().unwrap_or(Path::new(""));
        let joined = normalise(&dir.join(rel));
        return PathBuf::from(format!("{BUILTIN_PREFIX}{}", joined.display()));
    }
    let dir = base.parent().unwrap_or(Path::new(""));
    normalise(&dir.join(rel))
}

/// `path` without `.` components and with `dir/..` pairs removed (lexically; leading `..`
/// stay).
pub fn normalise(path: &Path) -> PathBuf {
    let mut out: Vec<Component> = Vec::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => match out.last() {
                Some(Component::Normal(_)) => {
                    out.pop();
                }
                Some(Component::RootDir) | Some(Component::Prefix(_)) => {}
                _ => out.push(c),
            },
            other => out.push(other),
        }
    }
    if out.is_empty() {
        return PathBuf::from(".");
    }
    out.iter().collect()
}

/// The name after `builtin:`, when `path` is a built-in name.
fn builtin_name(path: &Path) -> Option<&str> {
    path.to_str()?.strip_prefix(BUILTIN_PREFIX)
}

/// The built-in file `name` (normalised relative name, e.g. `scenes/empty_room.toml`).
pub fn builtin(name: &str) -> Option<&'static str> {
    lookup(name).map(|(_, text)| text)
}

fn lookup(name: &str) -> Option<(&'static str, &'static str)> {
    let n = normalise(Path::new(name));
    let n = n.to_str()?;
    BUILTIN.iter().find(|(k, _)| *k == n).copied()
}

/// The names of the built-in files.
pub fn builtin_names() -> impl Iterator<Item = &'static str> {
    BUILTIN.iter().map(|(n, _)| *n)
}

/// How names are looked up: the data directory (see the crate doc).
#[derive(Clone, Debug, Default)]
pub struct Search {
    /// The data directory searched for relative names missing from the working directory.
    pub data_dir: Option<PathBuf>,
}

impl Search {
    /// The search of this process: the data directory of [`DATA_DIR_ENV`] when set and
    /// not empty.
    pub fn from_env() -> Self {
        let data_dir = std::env::var_os(DATA_DIR_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from);
        Self { data_dir }
    }

    /// Read the data file `path` (see the crate doc for the rule).
    ///
    /// # Errors
    /// [`AssetError::NotFound`] naming the path and where it was looked for,
    /// [`AssetError::Io`] for a file that exists but cannot be read.
    pub fn read(&self, path: &Path) -> Result<DataFile, AssetError> {
        let shown = path.display().to_string();
        if let Some(name) = builtin_name(path) {
            return match lookup(name) {
                Some((n, text)) => Ok(DataFile {
                    origin: Origin::Builtin(n),
                    text: Cow::Borrowed(text),
                }),
                None => Err(AssetError::NotFound {
                    path: shown,
                    searched: format!("the built-in files are {}", list_builtin()),
                }),
            };
        }
        if path.exists() {
            return read_fs(path);
        }
        let mut searched = match std::env::current_dir() {
            Ok(d) if path.is_relative() => format!("not in the working directory {}", d.display()),
            _ => "not on the file system".to_string(),
        };
        if path.is_relative() {
            match &self.data_dir {
                Some(d) => {
                    let p = d.join(path);
                    if p.exists() {
                        return read_fs(&p);
                    }
                    searched += &format!(", nor in {DATA_DIR_ENV}={}", d.display());
                }
                None => searched += &format!(" ({DATA_DIR_ENV} is not set)"),
            }
            if let Some(s) = path.to_str()
                && let Some((n, text)) = lookup(s)
            {
                return Ok(DataFile {
                    origin: Origin::Builtin(n),
                    text: Cow::Borrowed(text),
                });
            }
            searched += &format!(", nor a built-in file ({})", list_builtin());
        }
        Err(AssetError::NotFound {
            path: shown,
            searched,
        })
    }
}

fn list_builtin() -> String {
    let dirs: Vec<&str> = {
        let mut d: Vec<&str> = BUILTIN
            .iter()
            .filter_map(|(n, _)| n.rsplit_once('/').map(|(d, _)| d))
            .collect();
        d.dedup();
        d
    };
    format!("{BUILTIN_PREFIX}{{{}}}/...", dirs.join(","))
}

fn read_fs(path: &Path) -> Result<DataFile, AssetError> {
    let text = std::fs::read_to_string(path).map_err(|e| AssetError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    Ok(DataFile {
        origin: Origin::File(path.to_path_buf()),
        text: Cow::Owned(text),
    })
}

/// [`Search::read`] with the search of this process ([`Search::from_env`]).
///
/// # Errors
/// As [`Search::read`].
pub fn read(path: &Path) -> Result<DataFile, AssetError> {
    Search::from_env().read(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(tag: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("walkvision-assets-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn builtin_files_are_the_source_tree_files_and_cover_its_data_folders() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        for (name, text) in BUILTIN {
            let disk = std::fs::read_to_string(root.join(name)).unwrap();
            assert_eq!(&disk, text, "{name}");
        }
        for dir in ["robots/hrp2", "scenes", "scenarios"] {
            for e in std::fs::read_dir(root.join(dir)).unwrap() {
                let name = format!("{dir}/{}", e.unwrap().file_name().to_string_lossy());
                assert!(builtin(&name).is_some(), "{name} is not built in");
            }
        }
    }

    #[test]
    fn builtin_names_resolve_inside_the_builtin_set() {
        let s = Search::default();
        let scene = s.read(Path::new("builtin:scenes/empty_room.toml")).unwrap();
        assert_eq!(scene.origin, Origin::Builtin("scenes/empty_room.toml"));
        assert_eq!(scene.name(), "builtin:scenes/empty_room.toml");
        let urdf = scene.join(Path::new("../robots/hrp2/hrp2.urdf"));
        assert_eq!(urdf, Path::new("builtin:robots/hrp2/hrp2.urdf"));
        let f = s.read(&urdf).unwrap();
        assert!(f.text.contains("<robot"));
        assert_eq!(
            join(
                Path::new("builtin:scenarios/walk.toml"),
                Path::new("x/./../y.toml")
            ),
            Path::new("builtin:scenarios/y.toml")
        );
        let e = s.read(Path::new("builtin:scenes/nope.toml")).unwrap_err();
        let msg = e.to_string();
        assert_eq!(msg.matches("builtin:scenes/nope.toml").count(), 1, "{msg}");
    }

    #[test]
    fn files_on_disk_come_first_then_the_data_dir_then_builtin() {
        let d = temp_dir("order");
        let data = d.join("data");
        std::fs::create_dir_all(data.join("scenes")).unwrap();
        std::fs::write(data.join("scenes/empty_room.toml"), "from the data dir").unwrap();
        std::fs::write(data.join("scenes/mine.toml"), "mine").unwrap();
        let user = d.join("user.toml");
        std::fs::write(&user, "user").unwrap();
        let none = Search::default();
        let with = Search {
            data_dir: Some(data.clone()),
        };
        // an existing path is that file
        let f = with.read(&user).unwrap();
        assert_eq!(f.text, "user");
        assert_eq!(f.origin, Origin::File(user.clone()));
        // a missing relative name: the data dir, then the built-in file
        let name = Path::new("scenes/empty_room.toml");
        let cwd_has_it = name.exists();
        if !cwd_has_it {
            assert_eq!(with.read(name).unwrap().text, "from the data dir");
            assert_eq!(
                none.read(name).unwrap().origin,
                Origin::Builtin("scenes/empty_room.toml")
            );
        }
        assert!(
            !none
                .read(Path::new("./scenarios/../scenarios/walk.toml"))
                .unwrap()
                .text
                .is_empty()
        );
        // a name found nowhere: one mention of the name, and where it was looked for
        let missing = Path::new("scenes/no_such_scene.toml");
        let msg = with.read(missing).unwrap_err().to_string();
        assert_eq!(msg.matches("no_such_scene.toml").count(), 1, "{msg}");
        assert!(
            msg.contains(DATA_DIR_ENV) && msg.contains("built-in"),
            "{msg}"
        );
        let msg = none.read(&d.join("absent.toml")).unwrap_err().to_string();
        assert_eq!(msg.matches("absent.toml").count(), 1, "{msg}");
        // a path inside a file on disk is relative to that file
        assert_eq!(
            join(
                &data.join("scenes/mine.toml"),
                Path::new("../robots/r.urdf")
            ),
            data.join("robots/r.urdf")
        );
        assert_eq!(join(&user, Path::new("/abs/x")), Path::new("/abs/x"));
        assert_eq!(
            join(
                Path::new("scenarios/walk.toml"),
                Path::new("../scenes/a.toml")
            ),
            Path::new("scenes/a.toml")
        );
        // a directory is not a file
        let msg = none.read(&d).unwrap_err().to_string();
        assert!(matches!(none.read(&d), Err(AssetError::Io { .. })), "{msg}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn normalise_is_lexical() {
        assert_eq!(normalise(Path::new("a/./b/../c")), Path::new("a/c"));
        assert_eq!(normalise(Path::new("../a/../../b")), Path::new("../../b"));
        assert_eq!(normalise(Path::new("/../a")), Path::new("/a"));
        assert_eq!(normalise(Path::new("./")), Path::new("."));
    }
}
