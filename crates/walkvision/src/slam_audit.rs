//! The measurement audit of `walkvision slam`: each image measurement of the filter
//! compared with where the feature's true 3-D point projects.
//!
//! When the dataset has `depth.txt` (TUM RGB-D: 16-bit PNG depth maps along the optical
//! axis, [`crate::tum::DEPTH_SCALE`] units per metre) and `groundtruth.txt`, a feature's
//! true point is its pixel at initialisation back-projected with the rendered depth from
//! the true camera pose. At every later match, that point is projected with the true pose
//! of the frame: the difference between the matched pixel and this projection is the
//! error of the image measurement alone (the filter's state is not involved). A feature
//! whose initial patch straddles a depth discontinuity (the depth over the patch spans more
//! than [`EDGE_RATIO`]) is flagged `edge`: its corner is not a fixed point of the scene.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use camera::{PinholeCamera, formats};
use nalgebra::{Vector2, Vector3};
use serde_json::json;
use slam::Observation;

use crate::tum::{self, FrameEntry, TimedPose};

/// A patch whose largest depth exceeds its smallest by more than this factor is on an
/// occlusion boundary.
pub const EDGE_RATIO: f32 = 1.1;

/// A feature's true point.
struct Truth {
    point: Vector3<f64>,
    edge: bool,
}

/// One audited match.
struct Row {
    frame: usize,
    map: usize,
    id: u64,
    measured: Vector2<f64>,
    /// The true point's projection (NaN without depth maps).
    truth: Vector2<f64>,
    predicted: Vector2<f64>,
    edge: bool,
}

/// The audit, filled frame by frame.
pub struct Audit {
    camera: PinholeCamera,
    half: usize,
    depth: Vec<FrameEntry>,
    truth: HashMap<(usize, u64), Option<Truth>>,
    rows: Vec<Row>,
    no_depth: usize,
    /// Features retired by the filter's innovation-sequence test.
    retired: Vec<(usize, u64)>,
}

impl Audit {
    /// An audit for the camera `camera`, patches of half-size `half`, depth maps `depth`.
    pub fn new(camera: PinholeCamera, half: usize, depth: Vec<FrameEntry>) -> Self {
        Self {
            camera,
            half,
            depth,
            truth: HashMap::new(),
            rows: Vec::new(),
            no_depth: 0,
            retired: Vec::new(),
        }
    }

    /// The depth map nearest to `time` within `tol`, in metres.
    fn depth_at(&self, dir: &Path, time: f64, tol: f64) -> Result<Option<camera::Image<f32>>> {
        let i = self.depth.partition_point(|f| f.time < time);
        let best = [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter(|&k| k < self.depth.len())
            .min_by(|&a, &b| {
                (self.depth[a].time - time)
                    .abs()
                    .total_cmp(&(self.depth[b].time - time).abs())
            });
        let Some(k) = best.filter(|&k| (self.depth[k].time - time).abs() <= tol) else {
            return Ok(None);
        };
        let p = tum::image_path(dir, &self.depth[k]);
        let bytes = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        match formats::decode_png(&bytes).with_context(|| format!("decoding {}", p.display()))? {
            formats::DecodedImage::Gray16(raw) => {
                Ok(Some(formats::depth_from_u16(&raw, tum::DEPTH_SCALE)))
            }
            _ => anyhow::bail!("{} is not a 16-bit depth map", p.display()),
        }
    }

    /// Audit the observations of frame `frame` (map `map`, ground truth `gt` of the frame).
    #[allow(clippy::too_many_arguments)]
    pub fn frame(
        &mut self,
        dir: &Path,
        frame: usize,
        time: f64,
        tol: f64,
        map: usize,
        gt: Option<&TimedPose>,
        obs: impl Iterator<Item = Observation>,
    ) -> Result<()> {
        let Some(gt) = gt else {
            return Ok(());
        };
        let obs: Vec<Observation> = obs.collect();
        let mut depth = None;
        if !self.depth.is_empty() && obs.iter().any(|o| o.new) {
            depth = self.depth_at(dir, time, tol)?;
        }
        for o in &obs {
            if o.new {
                let t = depth
                    .as_ref()
                    .and_then(|d| self.back_project(d, gt, o.predicted));
                if t.is_none() {
                    self.no_depth += 1;
                }
                self.truth.insert((map, o.id), t);
                continue;
            }
            let Some(z) = o.measured else {
                continue;
            };
            let t = self.truth.get(&(map, o.id)).and_then(|t| t.as_ref());
            let h = t
                .and_then(|t| {
                    self.camera
                        .project(&(gt.rotation.inverse() * (t.point - gt.position)))
                })
                .unwrap_or(Vector2::new(f64::NAN, f64::NAN));
            let edge = t.is_some_and(|t| t.edge);
            self.rows.push(Row {
                frame,
                map,
                id: o.id,
                measured: z,
                truth: h,
                predicted: o.predicted,
                edge,
            });
        }
        Ok(())
    }

    /// Record the features of map `map` that the filter retired (`Slam::retired`).
    pub fn retired(&mut self, map: usize, ids: &[u64]) {
        self.retired.extend(ids.iter().map(|&id| (map, id)));
    }

    fn back_project(
        &self,
        depth: &camera::Image<f32>,
        gt: &TimedPose,
        px: Vector2<f64>,
    ) -> Option<Truth> {
        let (u, v) = (px.x.round() as usize, px.y.round() as usize);
        let h = self.half;
        let (w, ht) = depth.dims();
        if u < h || v < h || u + h >= w || v + h >= ht {
            return None;
        }
        let z = *depth.get(u, v)?;
        if !(z.is_finite() && z > 0.0) {
            return None;
        }
        let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
        for y in v - h..=v + h {
            for x in u - h..=u + h {
                let d = depth.get(x, y).copied().unwrap_or(f32::INFINITY);
                lo = lo.min(d);
                hi = hi.max(d);
            }
        }
        let n = self.camera.undistort(px)?;
        let pc = Vector3::new(n.x, n.y, 1.0) * f64::from(z);
        Some(Truth {
            point: gt.position + gt.rotation * pc,
            edge: !(hi.is_finite() && hi <= EDGE_RATIO * lo),
        })
    }

    /// `measurements.csv`: one row per audited match.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "frame,map,id,measured_u,measured_v,true_u,true_v,error_u,error_v,predicted_u,\
             predicted_v,edge\n",
        );
        for r in &self.rows {
            let e = r.measured - r.truth;
            let _ = writeln!(
                s,
                "{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{}",
                r.frame,
                r.map,
                r.id,
                r.measured.x,
                r.measured.y,
                r.truth.x,
                r.truth.y,
                e.x,
                e.y,
                r.predicted.x,
                r.predicted.y,
                u8::from(r.edge)
            );
        }
        s
    }

    /// The summary: error statistics of all matches and of those off occlusion edges.
    pub fn summary(&self) -> serde_json::Value {
        let stats = |edge: Option<bool>| {
            let e: Vec<Vector2<f64>> = self
                .rows
                .iter()
                .filter(|r| r.truth.x.is_finite() && edge.is_none_or(|x| r.edge == x))
                .map(|r| r.measured - r.truth)
                .collect();
            if e.is_empty() {
                return json!({ "matches": 0 });
            }
            let n = e.len() as f64;
            let mean = e.iter().sum::<Vector2<f64>>() / n;
            let rms = (e.iter().map(|x| x.norm_squared()).sum::<f64>() / n).sqrt();
            let mut norms: Vec<f64> = e.iter().map(|x| x.norm()).collect();
            norms.sort_by(f64::total_cmp);
            let q = |p: f64| norms[((norms.len() - 1) as f64 * p).round() as usize];
            json!({
                "matches": e.len(),
                "mean_error_px": [mean.x, mean.y],
                "rms_error_px": rms,
                "median_error_px": q(0.5),
                "p95_error_px": q(0.95),
                "over_3px_fraction": norms.iter().filter(|&&x| x > 3.0).count() as f64 / n,
            })
        };
        let features = self.truth.len();
        let edge = self
            .truth
            .values()
            .filter(|t| t.as_ref().is_some_and(|t| t.edge))
            .count();
        let retired_edge = self
            .retired
            .iter()
            .filter(|k| {
                self.truth
                    .get(k)
                    .is_some_and(|t| t.as_ref().is_some_and(|t| t.edge))
            })
            .count();
        json!({
            "features": features,
            "features_on_occlusion_edges": edge,
            "retired": self.retired.len(),
            "retired_on_occlusion_edges": retired_edge,
            "features_without_depth": self.no_depth,
            "all": stats(None),
            "off_edges": stats(Some(false)),
            "on_edges": stats(Some(true)),
        })
    }
}
