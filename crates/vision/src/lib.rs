//! # walkvision-vision: the low-level vision server's algorithms
//!
//! The image processing of the paper's Low Level Vision Server (Stasse et al. 2008,
//! fig. 2 and sec. 7), as pure functions over [`camera`] images with preallocated
//! workspaces (no file I/O, no transport; the `walkvision` binary and the runtime open
//! files and move frames):
//!
//! - [`rectify`]: rectification maps from a ROS calibration (`P^-1`, `R^T`, plumb_bob,
//!   `K`), applied with bilinear interpolation.
//! - [`filter`]: separable Gaussian and box filters, Sobel gradients, Canny edges.
//! - [`sgm`]: semi-global matching (census cost, 4 or 8 paths, sub-pixel, left-right,
//!   uniqueness and speckle filtering), invalid = `f32::INFINITY`.
//! - [`depth`]: disparity to depth and to a point cloud, PLY, the turbo colour map.
//! - [`color`]: HSV segmentation, 8-connected components, blob statistics.
//! - [`ball`]: the pink-ball detector: circles in both images, epipolar match,
//!   triangulated sphere centre with its covariance, or an explicit [`ball::NotFound`].
//! - [`middlebury`]: the Middlebury 2014 `calib.txt`.
//! - [`synthetic`]: an analytic ray caster for test pairs with exact ground truth.
//!
//! ## Conventions
//! Pixel `(u, v)` has its centre at integer coordinates; camera frames are optical
//! (x right, y down, z forward), metres. Disparity `d = u_left - u_right` of the rectified
//! pair, depth `z = f B / (d + doffs)` ([`depth::StereoGeometry`]).

#![warn(missing_docs)]

pub mod ball;
pub mod color;
pub mod depth;
pub mod error;
pub mod filter;
pub mod middlebury;
pub mod rectify;
pub mod sgm;
#[cfg(target_arch = "x86_64")]
mod sgm_avx2;
pub mod synthetic;

pub use error::VisionError;
