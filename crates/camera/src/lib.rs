//! # walkvision-camera: camera models, images and their file formats
//!
//! The pieces every crate that produces or consumes images shares: the simulator renders
//! through these camera models, the low-level vision reads them back, the world model and
//! SLAM take their calibrations.
//!
//! - [`image`]: a row-major [`Image<T>`](image::Image) with the aliases used everywhere
//!   (grey, RGB, depth in metres, object ids, disparity).
//! - [`model`]: the pinhole camera with ROS's `plumb_bob` distortion (Brown-Conrady:
//!   `k1, k2, p1, p2, k3`), projection, distortion and its iterative inverse.
//! - [`info`]: ROS `camera_info` calibration (K, D, R, P; the YAML written by
//!   `camera_calibration_parsers`, and the lower-case ROS 2 message field names), read and
//!   written, and stereo pairs from two of them.
//! - [`formats`]: PNG (8-bit grey/RGB/RGBA, 16-bit grey, as TUM RGB-D depth maps use) and
//!   Middlebury PFM, from and to bytes.
//!
//! ## Conventions
//! Camera frames are *optical*: z forward along the optical axis, x right, y down, origin
//! at the optical centre; pixel `(u, v)` has its centre at integer coordinates, `u`
//! rightwards along a row, `v` downwards. Distances are metres.
//!
//! No I/O: every format is decoded from `&[u8]` and encoded into `Vec<u8>`; the binary
//! opens the files.

#![warn(missing_docs)]

pub mod error;
pub mod formats;
pub mod image;
pub mod info;
pub mod model;
mod yaml;

pub use error::CameraError;
pub use image::{DepthImage, GrayImage, IdImage, Image, RgbImage};
pub use info::{CameraInfo, StereoCalibration};
pub use model::{Distortion, PinholeCamera};
