//! [`Obstacle`]: a box lying on the floor, and its enlargement by the safety margin.

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use model::Se3;

use super::StepOverError;
use crate::footsteps::Pose2;

fn default_length() -> f64 {
    0.6
}

fn default_margin() -> f64 {
    0.03
}

/// A box obstacle on the floor. Its frame has its origin at the centre of the box's
/// footprint on the floor, x along the walking direction (the robot crosses it going
/// towards +x), z up. Units: m, rad.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// World x of the footprint's centre (m).
    pub x: f64,
    /// World y of the footprint's centre (m). Default 0.
    #[serde(default)]
    pub y: f64,
    /// Yaw of the obstacle frame (rad): its x axis is the walking direction. Default 0.
    #[serde(default)]
    pub yaw: f64,
    /// Size along the walking direction (m) (the paper's "width").
    pub width: f64,
    /// Height (m).
    pub height: f64,
    /// Size across the walking direction (m). Default 0.6.
    #[serde(default = "default_length")]
    pub length: f64,
    /// Safety margin added on every side and on top (m). Default 0.03 (Verrelst et al.
    /// 2006; Stasse et al. 2008, sec. 4).
    #[serde(default = "default_margin")]
    pub margin: f64,
}

impl Obstacle {
    /// An obstacle centred at `(x, 0)`, facing +x, with the default length (0.6 m) and
    /// margin (0.03 m).
    pub fn new(x: f64, width: f64, height: f64) -> Self {
        Self {
            x,
            y: 0.0,
            yaw: 0.0,
            width,
            height,
            length: default_length(),
            margin: default_margin(),
        }
    }

    /// Check that every size is finite and positive (margin >= 0).
    pub fn validate(&self) -> Result<(), StepOverError> {
        let check = |field: &'static str, v: f64, strict: bool| {
            if v.is_finite() && (v > 0.0 || (!strict && v >= 0.0)) {
                Ok(())
            } else {
                Err(StepOverError::InvalidObstacle {
                    field,
                    value: v,
                    message: if strict {
                        "must be finite and > 0".into()
                    } else {
                        "must be finite and >= 0".into()
                    },
                })
            }
        };
        check("width", self.width, true)?;
        check("height", self.height, true)?;
        check("length", self.length, true)?;
        check("margin", self.margin, false)?;
        for (f, v) in [("x", self.x), ("y", self.y), ("yaw", self.yaw)] {
            if !v.is_finite() {
                return Err(StepOverError::InvalidObstacle {
                    field: f,
                    value: v,
                    message: "must be finite".into(),
                });
            }
        }
        Ok(())
    }

    /// The enlarged box: `width + 2 margin`, `length + 2 margin`, `height + margin`, same
    /// footprint centre, margin 0.
    pub fn enlarged(&self) -> Obstacle {
        Obstacle {
            width: self.width + 2.0 * self.margin,
            length: self.length + 2.0 * self.margin,
            height: self.height + self.margin,
            margin: 0.0,
            ..*self
        }
    }

    /// The obstacle frame (footprint centre on the floor at `ground_z`) as a planar pose.
    pub fn frame(&self) -> Pose2 {
        Pose2::new(self.x, self.y, self.yaw)
    }

    /// Placement of the box's centre in the world (the floor at `ground_z`).
    pub fn centre(&self, ground_z: f64) -> Se3 {
        Se3::new(
            *Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw).matrix(),
            Vector3::new(self.x, self.y, ground_z + 0.5 * self.height),
        )
    }

    /// x of the near face (the one the robot meets first), in the obstacle frame: `-width/2`.
    pub fn near(&self) -> f64 {
        -0.5 * self.width
    }

    /// x of the far face, in the obstacle frame: `+width/2`.
    pub fn far(&self) -> f64 {
        0.5 * self.width
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enlargement_and_validation() {
        let o = Obstacle::new(0.5, 0.1, 0.05);
        let e = o.enlarged();
        assert!((e.width - 0.16).abs() < 1e-15 && (e.height - 0.08).abs() < 1e-15);
        assert!((e.length - 0.66).abs() < 1e-15 && e.margin == 0.0);
        assert!((e.near() + 0.08).abs() < 1e-15);
        assert!(o.validate().is_ok());
        let bad = Obstacle { height: -0.1, ..o };
        assert!(matches!(
            bad.validate(),
            Err(StepOverError::InvalidObstacle {
                field: "height",
                ..
            })
        ));
        let t: Obstacle = toml::from_str("x = 1.0\nwidth = 0.1\nheight = 0.1\n").unwrap();
        assert_eq!(t.margin, 0.03);
        assert!(toml::from_str::<Obstacle>("x = 1.0\nwidth = 0.1\nheight = 0.1\nh = 2\n").is_err());
    }
}
