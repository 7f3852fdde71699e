//! Data files named on the command line: one resolution for every subcommand, that of
//! the [`assets`] crate.
//!
//! A file named by the user is taken relative to the working directory; a relative name
//! that does not exist there is looked up in the data directory of `WALKVISION_DATA` (when
//! set), then among the files built into the binary (`robots/hrp2/*`, `scenes/*`,
//! `scenarios/*`; `builtin:NAME` names one explicitly). The defaults (`scenarios/walk.toml`,
//! `scenes/empty_room.toml`, `robots/hrp2/hrp2.urdf`) are therefore the built-in files
//! unless the working directory has its own, and every subcommand works from any
//! directory. Paths written inside a file are relative to that file.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use assets::{DataFile, Origin};
use model::Model;
use model::posture::{Armature, Posture};
use model::urdf::RootJoint;
use nalgebra::DVector;

/// Read the data file `path` (the error names it once).
pub fn read(path: &Path) -> Result<DataFile> {
    Ok(assets::read(path)?)
}

/// The file `name` beside `file` (`half_sitting.toml` beside a URDF), when it exists: on
/// disk beside a file on disk, among the built-in files beside a built-in file.
pub fn sidecar(file: &DataFile, name: &str) -> Option<PathBuf> {
    let p = file.join(Path::new(name));
    match &file.origin {
        Origin::File(_) => p.is_file().then_some(p),
        Origin::Builtin(_) => assets::read(&p).is_ok().then_some(p),
    }
}

/// A robot loaded from the command line.
pub struct Robot {
    /// The model (free-flyer root).
    pub model: Model,
    /// The initial configuration.
    pub q0: DVector<f64>,
    /// The URDF file, as resolved.
    pub urdf: DataFile,
}

/// Load the URDF `urdf` with a free-flyer root, the armature beside it when `armature`
/// is true and the file exists, and the posture `posture` (default: `half_sitting.toml`
/// beside the URDF).
pub fn load_robot(urdf: &Path, posture: Option<&Path>, armature: bool) -> Result<Robot> {
    let urdf = read(urdf)?;
    let mut model =
        Model::from_urdf_str(&urdf.text, RootJoint::FreeFlyer).with_context(|| urdf.name())?;
    if armature && let Some(p) = sidecar(&urdf, "armature.toml") {
        let f = read(&p)?;
        Armature::from_toml_str(&f.text, &f.name())?
            .apply(&mut model)
            .with_context(|| format!("applying the armature {}", f.name()))?;
    }
    let posture = match posture {
        Some(p) => read(p)?,
        None => read(&urdf.join(Path::new("half_sitting.toml")))
            .context("the default posture (half_sitting.toml beside the URDF; see --posture)")?,
    };
    let q0 = Posture::from_toml_str(&posture.text, &posture.name())?
        .configuration(&model)
        .with_context(|| format!("initial posture {}", posture.name()))?;
    Ok(Robot { model, q0, urdf })
}

/// Read a TOML data file into `T` (the error names the file).
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let f = read(path)?;
    toml::from_str::<T>(&f.text).with_context(|| format!("parsing {}", f.name()))
}
