//! The MonoSLAM extended Kalman filter (eq. 5-6): state, covariance and the per-frame step.

use camera::{GrayImage, PinholeCamera};
use nalgebra::{
    DMatrix, DVector, Matrix2, Matrix3, Matrix4, SMatrix, SVector, Vector2, Vector3, Vector4,
};

use crate::error::SlamError;
use crate::feature::{self, InverseDepth};
use crate::motion::{self, CameraState, MotionIncrement, Q, V, W, XV};
use crate::quat;
use crate::vision;

/// Parameters of the filter (immutable once the filter is built).
#[derive(Clone, Debug, PartialEq)]
pub struct SlamParams {
    /// The calibrated camera (images must have its size).
    pub camera: PinholeCamera,
    /// Standard deviation of the linear acceleration of the smooth-motion model, m/s^2.
    pub sigma_linear_acceleration: f64,
    /// Standard deviation of the angular acceleration of the smooth-motion model, rad/s^2.
    pub sigma_angular_acceleration: f64,
    /// Standard deviation of a feature measurement, pixels.
    pub sigma_pixel: f64,
    /// Initial inverse depth of a new feature, 1/m (Civera: 0.1 to 1).
    pub rho0: f64,
    /// Its standard deviation, 1/m; `rho0 - 1.96 sigma_rho <= 0` so that the 95 % region
    /// reaches infinity (checked).
    pub sigma_rho: f64,
    /// Capacity of the map (the covariance is preallocated for this many inverse-depth
    /// features).
    pub max_features: usize,
    /// At most this many features are measured per frame (the most informative ones).
    pub max_measured: usize,
    /// Half-size of the stored patches (5 gives 11x11).
    pub patch_half: usize,
    /// Minimum normalised correlation of a match.
    pub zncc_threshold: f32,
    /// Minimum Shi-Tomasi score (smaller structure-tensor eigenvalue over a 5x5 window,
    /// grey levels^2) of a new feature.
    pub min_corner_score: f32,
    /// Detection grid (columns, rows): new features go in cells where none is predicted.
    pub grid: (usize, usize),
    /// New features are initialised while fewer than this many are visible.
    pub target_visible: usize,
    /// At most this many new features per frame.
    pub max_new_per_frame: usize,
    /// Inverse-depth features are converted to XYZ below this linearity index.
    pub linearity_threshold: f64,
    /// After this many measurement attempts, a feature matched in fewer than half of them is
    /// deleted.
    pub delete_after_attempts: u32,
    /// Features are initialised only while the estimated camera speed is at least this,
    /// m/s (0: from the first frame, static or not).
    pub min_speed_for_init: f64,
    /// The active search is bounded to this many pixels from the prediction.
    pub max_search_radius: f64,
    /// Standard deviation of a gyro reading, rad/s.
    pub sigma_gyro: f64,
    /// Initial orientation `q^{WR}` `(w, x, y, z)` of the camera's optical frame in the world.
    pub initial_orientation: [f64; 4],
    /// Standard deviation of the initial linear velocity, m/s.
    pub sigma_initial_velocity: f64,
    /// Standard deviation of the initial angular velocity, rad/s.
    pub sigma_initial_angular_velocity: f64,
    /// 1-point RANSAC (Civera, Grasa, Davison, Montiel 2010) over the matches before the
    /// update: hypotheses from single matches, the largest consensus updated first, the
    /// other matches re-tested (chi-square, 95 %) against the updated prediction.
    pub ransac: bool,
    /// A match supports a 1-point hypothesis within this many pixels.
    pub ransac_threshold: f64,
    /// At most this many 1-point hypotheses per frame (fewer when the consensus found is
    /// large: `log(0.01) / log(1 - inlier fraction)`).
    pub ransac_max_hypotheses: usize,
    /// Features not matched for more than this many frames are searched in a window of
    /// up to [`SlamParams::wide_search_radius`] pixels (loop closure).
    pub wide_search_after: u32,
    /// Search bound for features lost for a while, pixels.
    pub wide_search_radius: f64,
    /// At most this many wide searches per frame (each costs up to a
    /// `(2 wide_search_radius)^2` window of correlations); the others search the usual
    /// window this frame.
    pub max_wide_searches: usize,
    /// Warp each stored patch to its predicted appearance before matching (Davison et al.
    /// 2007): the patch is taken as a small plane facing the camera that first saw it, and
    /// the affine map of the predicted view (the homography's linearisation at the
    /// feature) resamples a larger stored window of the first image. Without it, a fixed
    /// template is correlated with a view that foreshortening and rotation have changed,
    /// and the peak slides with the texture.
    pub warp_patches: bool,
    /// A new feature's whole patch must constrain both image directions: the smaller
    /// eigenvalue of its structure tensor (over the patch) at least this fraction of the
    /// larger. Patches dominated by one edge (a wall's top against the background, a
    /// table's rim) slide along it when matched.
    pub min_patch_isotropy: f32,
    /// The innovation-sequence test against features on occlusion boundaries: over the
    /// last this many matches of a feature (at most [`INNOVATION_WINDOW_MAX`]; 0 turns the
    /// test off), the whitened innovations `L^-1 (z - h)` (`S = L L^T`, before the update)
    /// of a fixed scene point are independent standard normal, so their mean times
    /// `sqrt(window)` is standard normal in 2-D. A corner formed by a foreground edge and
    /// the background behind it is no fixed point: it slides as the view changes, and the
    /// filter, which takes it for one, lags behind it, so that its innovations keep one
    /// direction. Only image measurements enter the test.
    pub innovation_window: usize,
    /// A feature whose `window |mean whitened innovation|^2` exceeds this (chi-square, 2
    /// degrees of freedom; 13.8 is the 99.9 % quantile) is retired: the match is not used
    /// and the feature is deleted.
    pub innovation_bias_chi2: f64,
}

/// The largest [`SlamParams::innovation_window`] (the per-feature ring of innovations is
/// stored inline).
pub const INNOVATION_WINDOW_MAX: usize = 32;

/// The orientation of an optical frame looking along world +x with world z up
/// (optical x = world -y, optical y = world -z, optical z = world x).
pub fn level_camera_orientation() -> [f64; 4] {
    let m = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let q = quat::from_matrix(&m);
    [q[0], q[1], q[2], q[3]]
}

impl SlamParams {
    /// Defaults for a 320x240 wide-angle camera at 30 Hz on a walking robot.
    pub fn new(camera: PinholeCamera) -> Self {
        Self {
            camera,
            sigma_linear_acceleration: 1.0,
            sigma_angular_acceleration: 2.0,
            sigma_pixel: 1.0,
            rho0: 0.4,
            sigma_rho: 0.25,
            max_features: 100,
            max_measured: 14,
            patch_half: 5,
            zncc_threshold: 0.8,
            min_corner_score: 20.0,
            grid: (4, 3),
            target_visible: 14,
            max_new_per_frame: 2,
            linearity_threshold: 0.1,
            delete_after_attempts: 10,
            min_speed_for_init: 0.02,
            max_search_radius: 25.0,
            sigma_gyro: 0.01,
            initial_orientation: level_camera_orientation(),
            sigma_initial_velocity: 0.05,
            sigma_initial_angular_velocity: 0.05,
            ransac: false,
            ransac_threshold: 2.0,
            ransac_max_hypotheses: 50,
            wide_search_after: 30,
            wide_search_radius: 60.0,
            max_wide_searches: 2,
            warp_patches: true,
            min_patch_isotropy: 0.2,
            innovation_window: 10,
            innovation_bias_chi2: 13.8,
        }
    }

    /// Check the parameters.
    ///
    /// # Errors
    /// [`SlamError::Parameter`] naming the first bad one, or the camera's own error.
    pub fn validate(&self) -> Result<(), SlamError> {
        self.camera.validate()?;
        let positive = [
            ("sigma_linear_acceleration", self.sigma_linear_acceleration),
            (
                "sigma_angular_acceleration",
                self.sigma_angular_acceleration,
            ),
            ("sigma_pixel", self.sigma_pixel),
            ("rho0", self.rho0),
            ("sigma_rho", self.sigma_rho),
            ("linearity_threshold", self.linearity_threshold),
            ("max_search_radius", self.max_search_radius),
            ("wide_search_radius", self.wide_search_radius),
            ("ransac_threshold", self.ransac_threshold),
            ("sigma_gyro", self.sigma_gyro),
            ("innovation_bias_chi2", self.innovation_bias_chi2),
            ("sigma_initial_velocity", self.sigma_initial_velocity),
            (
                "sigma_initial_angular_velocity",
                self.sigma_initial_angular_velocity,
            ),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(SlamError::Parameter {
                    name,
                    value,
                    reason: "must be finite and positive",
                });
            }
        }
        if self.rho0 - 1.96 * self.sigma_rho > 0.0 {
            return Err(SlamError::Parameter {
                name: "sigma_rho",
                value: self.sigma_rho,
                reason: "the 95 % region of the inverse depth must reach 0 (infinity)",
            });
        }
        let counts = [
            ("max_features", self.max_features),
            ("max_measured", self.max_measured),
            ("patch_half", self.patch_half),
            ("grid columns", self.grid.0),
            ("grid rows", self.grid.1),
            ("ransac_max_hypotheses", self.ransac_max_hypotheses),
        ];
        for (name, value) in counts {
            if value == 0 {
                return Err(SlamError::Parameter {
                    name,
                    value: 0.0,
                    reason: "must be at least 1",
                });
            }
        }
        if !(self.zncc_threshold.is_finite()
            && self.zncc_threshold > 0.0
            && self.zncc_threshold < 1.0)
        {
            return Err(SlamError::Parameter {
                name: "zncc_threshold",
                value: self.zncc_threshold as f64,
                reason: "must lie in (0, 1)",
            });
        }
        if !(self.min_patch_isotropy >= 0.0 && self.min_patch_isotropy < 1.0) {
            return Err(SlamError::Parameter {
                name: "min_patch_isotropy",
                value: f64::from(self.min_patch_isotropy),
                reason: "must lie in [0, 1)",
            });
        }
        if self.innovation_window > INNOVATION_WINDOW_MAX {
            return Err(SlamError::Parameter {
                name: "innovation_window",
                value: self.innovation_window as f64,
                reason: "must be at most INNOVATION_WINDOW_MAX (32)",
            });
        }
        let q = self.initial_orientation;
        let nq = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if nq.is_nan() || (nq - 1.0).abs() >= 1e-6 {
            return Err(SlamError::Parameter {
                name: "initial_orientation",
                value: nq,
                reason: "must be a unit quaternion (w, x, y, z); the value is its norm",
            });
        }
        let need = 2 * (self.patch_half + 2) + 1;
        if self.camera.width < need || self.camera.height < need {
            return Err(SlamError::Parameter {
                name: "patch_half",
                value: self.patch_half as f64,
                reason: "patches do not fit in the image",
            });
        }
        Ok(())
    }
}

/// A map feature as the caller sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landmark {
    /// Stable id (in order of creation).
    pub id: u64,
    /// World position, metres (for an inverse-depth feature, `anchor + m / rho`).
    pub position: Vector3<f64>,
    /// Whether it is still in inverse-depth form.
    pub inverse_depth: bool,
    /// Measurement attempts.
    pub attempts: u32,
    /// Successful matches.
    pub matches: u32,
}

/// One map feature's part in the last frame ([`Slam::observations`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// The feature's id ([`Landmark::id`]).
    pub id: u64,
    /// The pixel predicted from the state before the update (for a new feature, the pixel
    /// it was initialised at).
    pub predicted: Vector2<f64>,
    /// The matched pixel (sub-pixel), when the feature was searched, matched and kept by
    /// the outlier rejection; `None` otherwise.
    pub measured: Option<Vector2<f64>>,
    /// Whether the feature was initialised in this frame.
    pub new: bool,
}

/// What happened in one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameReport {
    /// Features predicted inside the image.
    pub visible: usize,
    /// Features searched for (selected by information).
    pub searched: usize,
    /// Features matched and used in the update.
    pub matched: usize,
    /// Matches rejected as outliers by the 1-point RANSAC.
    pub rejected: usize,
    /// Features searched in the wide window (not matched for a while).
    pub wide_searches: usize,
    /// New features.
    pub initialised: usize,
    /// Features converted from inverse depth to XYZ.
    pub converted: usize,
    /// Features deleted by map management (including the retired ones).
    pub deleted: usize,
    /// Features retired by the innovation-sequence test
    /// ([`SlamParams::innovation_window`]).
    pub retired: usize,
    /// Features in the map after the frame.
    pub features: usize,
    /// Whether the innovation covariance failed to factorise (update skipped).
    pub update_failed: bool,
}

#[derive(Clone, Debug)]
struct Feature {
    id: u64,
    xyz: bool,
    offset: usize,
    slot: usize,
    norm: f32,
    attempts: u32,
    matches: u32,
    visible: bool,
    selected: bool,
    /// Matched by correlation this frame.
    found: bool,
    /// Used in the current batch update.
    inlier: bool,
    /// Frame of the last match (or of the initialisation).
    last_matched: u64,
    /// The pixel, camera position and orientation of the first observation (the warp's
    /// reference view).
    first_pixel: Vector2<f64>,
    first_position: Vector3<f64>,
    first_orientation: Vector4<f64>,
    h: Vector2<f64>,
    z: Vector2<f64>,
    /// The last whitened innovations (a ring), how many are stored and the next slot.
    innovations: [Vector2<f64>; INNOVATION_WINDOW_MAX],
    innovation_count: usize,
    innovation_next: usize,
    /// Failed the innovation-sequence test: deleted by map management.
    retire: bool,
    /// d h / d [r, q, y] (2 x (7 + dim)), zero-padded to 13 columns.
    hcat: SMatrix<f64, 2, 13>,
    s: Matrix2<f64>,
}

impl Feature {
    fn dim(&self) -> usize {
        if self.xyz { 3 } else { 6 }
    }
    fn index(&self, k: usize) -> usize {
        if k < 7 { k } else { self.offset + k - 7 }
    }
}

/// The filter: parameters, state, covariance, map and preallocated workspace.
#[derive(Clone, Debug)]
pub struct Slam {
    params: SlamParams,
    n: usize,
    x: DVector<f64>,
    p: DMatrix<f64>,
    features: Vec<Feature>,
    patches: Vec<f32>,
    /// Per slot, the first image's window of half-size `2 patch_half` (raw grey levels),
    /// resampled by the warp.
    windows: Vec<f32>,
    /// The warped zero-mean patch of the feature being searched.
    warped: Vec<f32>,
    free_slots: Vec<usize>,
    pht: DMatrix<f64>,
    /// `W^T` of the update (state x measurement rows).
    wbuf: DMatrix<f64>,
    /// The state correction of the update.
    dx: DVector<f64>,
    /// Offsets of inverse-depth blocks of features deleted to make room in this frame,
    /// reused by the features initialised next (no O(n^2) compaction of the covariance
    /// per replaced feature); those left unused are removed at the end of the frame.
    holes: Vec<usize>,
    s: DMatrix<f64>,
    nu: DVector<f64>,
    tmp: DMatrix<f64>,
    /// State of a 1-point RANSAC hypothesis.
    xh: DVector<f64>,
    rng: u64,
    order: Vec<(f64, usize)>,
    cells: Vec<u32>,
    next_id: u64,
    frame: u64,
    /// Features deleted to make room in the last frame.
    made_room: usize,
    /// Ids of the features retired in the last frame.
    retired: Vec<u64>,
}

fn cholesky_in_place(a: &mut DMatrix<f64>, n: usize) -> bool {
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let l = d.sqrt();
        a[(j, j)] = l;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / l;
        }
    }
    true
}

/// The 95 % quantile of the chi-square distribution with 2 degrees of freedom.
const CHI2_2DOF_95: f64 = 5.991;

/// The predicted pixel of feature `f` from the state `x` and `d h / d [r, q, y]`
/// (zero-padded to 13 columns); `None` behind the camera.
fn project_feature(
    cam: &PinholeCamera,
    x: &DVector<f64>,
    f: &Feature,
) -> Option<(Vector2<f64>, SMatrix<f64, 2, 13>)> {
    let r = Vector3::new(x[0], x[1], x[2]);
    let q = Vector4::new(x[Q], x[Q + 1], x[Q + 2], x[Q + 3]);
    let o = f.offset;
    let mut hcat = SMatrix::<f64, 2, 13>::zeros();
    if f.xyz {
        let p = Vector3::new(x[o], x[o + 1], x[o + 2]);
        let (pc, dr, dq, dy) = feature::camera_point_xyz(&r, &q, &p);
        feature::project(cam, &pc).map(|(h, j)| {
            hcat.fixed_view_mut::<2, 3>(0, 0).copy_from(&(j * dr));
            hcat.fixed_view_mut::<2, 4>(0, 3).copy_from(&(j * dq));
            hcat.fixed_view_mut::<2, 3>(0, 7).copy_from(&(j * dy));
            (h, hcat)
        })
    } else {
        let y = InverseDepth::from_fn(|i, _| x[o + i]);
        let (pc, dr, dq, dy) = feature::camera_point_inverse_depth(&r, &q, &y);
        feature::project(cam, &pc).map(|(h, j)| {
            hcat.fixed_view_mut::<2, 3>(0, 0).copy_from(&(j * dr));
            hcat.fixed_view_mut::<2, 4>(0, 3).copy_from(&(j * dq));
            hcat.fixed_view_mut::<2, 6>(0, 7).copy_from(&(j * dy));
            (h, hcat)
        })
    }
}

impl Slam {
    /// A filter at the origin with the parameters' initial orientation, zero velocity and
    /// no landmark. All buffers are sized here for `max_features` inverse-depth features.
    ///
    /// # Errors
    /// As [`SlamParams::validate`].
    pub fn new(params: SlamParams) -> Result<Self, SlamError> {
        params.validate()?;
        let max_dim = XV + 6 * params.max_features;
        let rows = (2 * params.max_measured).max(3);
        let area = (2 * params.patch_half + 1) * (2 * params.patch_half + 1);
        let mut x = DVector::zeros(max_dim);
        for k in 0..4 {
            x[Q + k] = params.initial_orientation[k];
        }
        let mut p = DMatrix::zeros(max_dim, max_dim);
        for k in 0..7 {
            p[(k, k)] = 1e-12;
        }
        for k in 0..3 {
            p[(V + k, V + k)] = params.sigma_initial_velocity.powi(2);
            p[(W + k, W + k)] = params.sigma_initial_angular_velocity.powi(2);
        }
        let cells = params.grid.0 * params.grid.1;
        Ok(Self {
            n: XV,
            x,
            p,
            features: Vec::with_capacity(params.max_features),
            patches: vec![0.0; area * params.max_features],
            windows: vec![0.0; (4 * params.patch_half + 1).pow(2) * params.max_features],
            warped: vec![0.0; area],
            free_slots: (0..params.max_features).rev().collect(),
            pht: DMatrix::zeros(max_dim, rows),
            wbuf: DMatrix::zeros(max_dim, rows),
            dx: DVector::zeros(max_dim),
            holes: Vec::with_capacity(params.max_new_per_frame),
            s: DMatrix::zeros(rows, rows),
            nu: DVector::zeros(rows),
            tmp: DMatrix::zeros(4, max_dim),
            xh: DVector::zeros(max_dim),
            rng: 0x9E37_79B9_7F4A_7C15,
            order: Vec::with_capacity(params.max_features),
            cells: vec![0; cells],
            next_id: 0,
            frame: 0,
            made_room: 0,
            retired: Vec::with_capacity(params.max_features),
            params,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SlamParams {
        &self.params
    }

    /// Set the velocity estimate (world-frame linear, camera-frame angular), e.g. from the
    /// generator's first planned motion, keeping the covariance.
    pub fn set_velocity(&mut self, v_world: Vector3<f64>, omega_camera: Vector3<f64>) {
        for k in 0..3 {
            self.x[V + k] = v_world[k];
            self.x[W + k] = omega_camera[k];
        }
    }

    /// Camera position `r^W`, metres.
    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.x[0], self.x[1], self.x[2])
    }

    /// Camera orientation `q^{WR}` `(w, x, y, z)` (optical frame to world).
    pub fn orientation(&self) -> Vector4<f64> {
        Vector4::new(self.x[Q], self.x[Q + 1], self.x[Q + 2], self.x[Q + 3])
    }

    /// Camera linear velocity, world frame, m/s.
    pub fn velocity(&self) -> Vector3<f64> {
        Vector3::new(self.x[V], self.x[V + 1], self.x[V + 2])
    }

    /// Dimension of the state (13 + 6 per inverse-depth + 3 per XYZ feature).
    pub fn state_dim(&self) -> usize {
        self.n
    }

    /// The state vector.
    pub fn state(&self) -> nalgebra::DVectorView<'_, f64> {
        self.x.rows(0, self.n)
    }

    /// The covariance (the used `state_dim()` square).
    pub fn covariance(&self) -> nalgebra::DMatrixView<'_, f64> {
        self.p.view((0, 0), (self.n, self.n))
    }

    /// Number of map features.
    pub fn feature_count(&self) -> usize {
        self.features.len()
    }

    /// The map.
    pub fn landmarks(&self) -> impl Iterator<Item = Landmark> + '_ {
        self.features.iter().map(|f| {
            let o = f.offset;
            let position = if f.xyz {
                Vector3::new(self.x[o], self.x[o + 1], self.x[o + 2])
            } else {
                feature::inverse_depth_to_point(&self.inverse_depth(o))
            };
            Landmark {
                id: f.id,
                position,
                inverse_depth: !f.xyz,
                attempts: f.attempts,
                matches: f.matches,
            }
        })
    }

    /// The features searched, matched or initialised in the last [`Slam::step`], in map
    /// order: what the image measured, for audits against ground truth and for display.
    pub fn observations(&self) -> impl Iterator<Item = Observation> + '_ {
        let frame = self.frame;
        self.features
            .iter()
            .filter(move |f| f.selected || f.found || (f.attempts == 0 && f.last_matched == frame))
            .map(move |f| Observation {
                id: f.id,
                predicted: f.h,
                measured: f.found.then_some(f.z),
                new: f.attempts == 0 && f.last_matched == frame,
            })
    }

    fn inverse_depth(&self, o: usize) -> InverseDepth {
        InverseDepth::from_fn(|i, _| self.x[o + i])
    }

    fn camera_state(&self) -> CameraState {
        CameraState::from_fn(|i, _| self.x[i])
    }

    /// One frame: predict (with the generator's motion increment when given, constant
    /// velocity otherwise), update with the gyro when given (camera-frame angular velocity,
    /// rad/s), measure the most informative predicted features by active search, convert,
    /// delete and initialise features (new ones only while the camera moves).
    ///
    /// # Errors
    /// [`SlamError::ImageSize`] for an image of the wrong size, [`SlamError::Parameter`] for
    /// a non-positive `dt`, [`SlamError::NonFinite`] for a NaN input. The filter is unchanged
    /// on error.
    pub fn step(
        &mut self,
        image: &GrayImage,
        dt: f64,
        control: Option<&MotionIncrement>,
        gyro: Option<Vector3<f64>>,
    ) -> Result<FrameReport, SlamError> {
        let cam = &self.params.camera;
        if image.width() != cam.width || image.height() != cam.height {
            return Err(SlamError::ImageSize {
                width: cam.width,
                height: cam.height,
                got_width: image.width(),
                got_height: image.height(),
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SlamError::Parameter {
                name: "dt",
                value: dt,
                reason: "the frame interval must be finite and positive",
            });
        }
        if control.is_some_and(|c| !c.is_finite()) {
            return Err(SlamError::NonFinite { name: "control" });
        }
        if gyro.is_some_and(|g| !g.iter().all(|x| x.is_finite())) {
            return Err(SlamError::NonFinite { name: "gyro" });
        }
        self.frame += 1;
        let mut report = FrameReport::default();
        self.predict(dt, control);
        if let Some(g) = gyro {
            report.update_failed |= !self.update_gyro(&g);
        }
        self.normalise_quaternion();
        self.measure(image, &mut report);
        self.normalise_quaternion();
        report.converted = self.convert_features();
        report.deleted = self.manage_map();
        if self.velocity().norm() >= self.params.min_speed_for_init {
            report.initialised = self.initialise_features(image, report.visible);
            report.deleted += self.made_room;
        }
        self.symmetrise();
        report.features = self.features.len();
        Ok(report)
    }

    fn predict(&mut self, dt: f64, control: Option<&MotionIncrement>) {
        let xv = self.camera_state();
        let (new, f, g, nq, qw) = match control {
            Some(c) => {
                let mut u = SVector::<f64, 6>::zeros();
                u.fixed_rows_mut::<3>(0).copy_from(&c.delta_position);
                u.fixed_rows_mut::<3>(3).copy_from(&c.delta_rotation);
                match &c.anchor {
                    Some(anchor) => {
                        let (x, f, g, qw) = motion::anchored(&xv, &u, dt, anchor);
                        // The deviation model replaces the increment's translation noise.
                        let mut nq = c.covariance;
                        for i in 0..3 {
                            for j in 0..6 {
                                nq[(i, j)] = 0.0;
                                nq[(j, i)] = 0.0;
                            }
                        }
                        (x, f, g, nq, Some(qw))
                    }
                    None => {
                        let (x, f, g) = motion::control(&xv, &u, dt);
                        (x, f, g, c.covariance, None)
                    }
                }
            }
            None => {
                let (x, f, g) = motion::constant_velocity(&xv, &SVector::zeros(), dt);
                let mut nq = SMatrix::<f64, 6, 6>::zeros();
                let (sa, sw) = (
                    self.params.sigma_linear_acceleration * dt,
                    self.params.sigma_angular_acceleration * dt,
                );
                for i in 0..3 {
                    nq[(i, i)] = sa * sa;
                    nq[(i + 3, i + 3)] = sw * sw;
                }
                (x, f, g, nq, None)
            }
        };
        for i in 0..XV {
            self.x[i] = new[i];
        }
        let pxx = SMatrix::<f64, XV, XV>::from_fn(|i, j| self.p[(i, j)]);
        let mut pxx = f * pxx * f.transpose() + g * nq * g.transpose();
        if let Some(qw) = qw {
            pxx += qw;
        }
        for j in 0..XV {
            for i in 0..XV {
                self.p[(i, j)] = pxx[(i, j)];
            }
        }
        for c in XV..self.n {
            let col = SVector::<f64, XV>::from_fn(|i, _| self.p[(i, c)]);
            let nc = f * col;
            for i in 0..XV {
                self.p[(i, c)] = nc[i];
                self.p[(c, i)] = nc[i];
            }
        }
    }

    fn update_gyro(&mut self, g: &Vector3<f64>) -> bool {
        let n = self.n;
        for j in 0..n {
            for k in 0..3 {
                self.pht[(j, k)] = self.p[(j, W + k)];
            }
        }
        let var = self.params.sigma_gyro * self.params.sigma_gyro;
        for a in 0..3 {
            for b in 0..3 {
                self.s[(a, b)] = self.p[(W + a, W + b)] + if a == b { var } else { 0.0 };
            }
            self.nu[a] = g[a] - self.x[W + a];
        }
        self.apply_update(3)
    }

    /// The EKF update with `pht = P H^T` (n x rows), `s = H P H^T + R` and `nu` filled:
    /// `x += K nu`, `P -= (P H^T) S^-1 (H P)` (dense lower triangle, mirrored).
    fn apply_update(&mut self, rows: usize) -> bool {
        let n = self.n;
        if !cholesky_in_place(&mut self.s, rows) {
            return false;
        }
        // W = S^-1 (P H^T)^T, kept as its transpose (`wbuf` column k = row k of W, over
        // the state): the two triangular solves run for every state entry at once, one
        // contiguous axpy per pair of measurement rows (the same operations, in the same
        // order, as one solve per state entry).
        let ld = self.wbuf.nrows();
        let ldh = self.pht.nrows();
        {
            let (s, pht, w) = (&self.s, self.pht.as_slice(), self.wbuf.as_mut_slice());
            for k in 0..rows {
                w[k * ld..k * ld + n].copy_from_slice(&pht[k * ldh..k * ldh + n]);
            }
            for i in 0..rows {
                let (done, rest) = w.split_at_mut(i * ld);
                let wi = &mut rest[..n];
                for k in 0..i {
                    crate::dense::axpy_neg(wi, s[(i, k)], &done[k * ld..k * ld + n]);
                }
                crate::dense::divide(wi, s[(i, i)]);
            }
            for i in (0..rows).rev() {
                let (head, tail) = w.split_at_mut((i + 1) * ld);
                let wi = &mut head[i * ld..i * ld + n];
                for k in i + 1..rows {
                    let off = (k - i - 1) * ld;
                    crate::dense::axpy_neg(wi, s[(k, i)], &tail[off..off + n]);
                }
                crate::dense::divide(wi, s[(i, i)]);
            }
        }
        {
            let dx = &mut self.dx.as_mut_slice()[..n];
            dx.fill(0.0);
            let w = self.wbuf.as_slice();
            for k in 0..rows {
                crate::dense::axpy(dx, self.nu[k], &w[k * ld..k * ld + n]);
            }
            for (x, d) in self.x.as_mut_slice()[..n].iter_mut().zip(dx.iter()) {
                *x += d;
            }
        }
        // Lower triangle of P -= (P H^T) W, mirrored in the same pass: half the flops of the full
        // product and no allocation (register-blocked kernels, `crate::dense`).
        let ldp = self.p.nrows();
        let (p, pht, w) = (
            self.p.as_mut_slice(),
            self.pht.as_slice(),
            self.wbuf.as_slice(),
        );
        crate::dense::lower_downdate_mirrored(p, ldp, pht, ldh, w, ld, n, rows);
        true
    }

    /// Fill `warped` with feature `i`'s patch as the predicted view should see it and
    /// return its norm; `None` (use the stored patch) when the feature has no finite point,
    /// the affine map is degenerate, or the warped patch would need pixels outside the
    /// stored window (the view changed by more than a factor 2).
    fn warp(&mut self, i: usize) -> Option<f32> {
        let cam = self.params.camera;
        let f = &self.features[i];
        let o = f.offset;
        let point = if f.xyz {
            Vector3::new(self.x[o], self.x[o + 1], self.x[o + 2])
        } else {
            let y = self.inverse_depth(o);
            if y[5].is_nan() || y[5] <= 1e-6 {
                return None;
            }
            feature::inverse_depth_to_point(&y)
        };
        let normal = (point - f.first_position).try_normalize(1e-9)?;
        let r = self.position();
        let q = self.orientation();
        let rt = quat::rot(&q).transpose();
        let r0 = quat::rot(&f.first_orientation);
        let view = |px: Vector2<f64>| -> Option<Vector2<f64>> {
            let n = cam.undistort(px)?;
            let d = r0 * Vector3::new(n.x, n.y, 1.0);
            let den = normal.dot(&d);
            if den <= 1e-9 {
                return None;
            }
            let p = f.first_position + d * (normal.dot(&(point - f.first_position)) / den);
            feature::project(&cam, &(rt * (p - r))).map(|(h, _)| h)
        };
        let c = view(f.first_pixel)?;
        let a0 = view(f.first_pixel + Vector2::new(1.0, 0.0))? - c;
        let a1 = view(f.first_pixel + Vector2::new(0.0, 1.0))? - c;
        let b = Matrix2::from_columns(&[a0, a1]).try_inverse()?;
        let half = self.params.patch_half;
        let big = 2 * half;
        let side = 2 * big + 1;
        let window = &self.windows[f.slot * side * side..(f.slot + 1) * side * side];
        let lim = (big - 1) as f64;
        let mut k = 0;
        let mut sum = 0.0f32;
        for dy in -(half as i32)..=half as i32 {
            for dx in -(half as i32)..=half as i32 {
                let s = b * Vector2::new(f64::from(dx), f64::from(dy));
                if !(s.x.abs() <= lim && s.y.abs() <= lim) {
                    return None;
                }
                let (x, y) = (s.x + big as f64, s.y + big as f64);
                let (x0, y0) = (x.floor(), y.floor());
                let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
                let j = y0 as usize * side + x0 as usize;
                let v = (1.0 - fy) * ((1.0 - fx) * window[j] + fx * window[j + 1])
                    + fy * ((1.0 - fx) * window[j + side] + fx * window[j + side + 1]);
                self.warped[k] = v;
                sum += v;
                k += 1;
            }
        }
        let mean = sum / k as f32;
        let mut n2 = 0.0f32;
        for p in self.warped[..k].iter_mut() {
            *p -= mean;
            n2 += *p * *p;
        }
        Some(n2.sqrt())
    }

    fn predict_feature(&mut self, i: usize) {
        let cam = self.params.camera;
        let (proj, hcat) = match project_feature(&cam, &self.x, &self.features[i]) {
            Some((h, j)) => (Some(h), j),
            None => (None, SMatrix::zeros()),
        };
        let m = (self.params.patch_half + 2) as f64;
        let inside = |h: &Vector2<f64>| {
            h.x >= m && h.y >= m && h.x < cam.width as f64 - m && h.y < cam.height as f64 - m
        };
        let f = &self.features[i];
        let (visible, h, s) = match proj {
            Some(h) if inside(&h) => {
                let d = 7 + f.dim();
                let psub = SMatrix::<f64, 13, 13>::from_fn(|a, b| {
                    if a < d && b < d {
                        self.p[(f.index(a), f.index(b))]
                    } else {
                        0.0
                    }
                });
                let var = self.params.sigma_pixel * self.params.sigma_pixel;
                let s = hcat * psub * hcat.transpose() + Matrix2::identity() * var;
                (s.iter().all(|x| x.is_finite()), h, s)
            }
            _ => (false, Vector2::zeros(), Matrix2::identity()),
        };
        let f = &mut self.features[i];
        f.visible = visible;
        f.h = h;
        f.s = s;
        f.hcat = hcat;
    }

    /// Search feature `i` (in the wide window if it has been lost for a while and
    /// `allow_wide`); whether the wide window was used.
    fn search(&mut self, image: &GrayImage, i: usize, allow_wide: bool) -> bool {
        let warped = if self.params.warp_patches {
            self.warp(i)
        } else {
            None
        };
        let half = self.params.patch_half;
        let area = (2 * half + 1) * (2 * half + 1);
        let f = &self.features[i];
        let Some(sinv) = f.s.try_inverse() else {
            return false;
        };
        let wide = allow_wide
            && self.frame.saturating_sub(f.last_matched) > u64::from(self.params.wide_search_after);
        let rmax = if wide {
            self.params
                .wide_search_radius
                .max(self.params.max_search_radius)
        } else {
            self.params.max_search_radius
        };
        let bx = (3.0 * f.s[(0, 0)].sqrt()).min(rmax);
        let by = (3.0 * f.s[(1, 1)].sqrt()).min(rmax);
        let m = (half + 1) as f64;
        let (w, h) = (image.width() as f64, image.height() as f64);
        let u0 = (f.h.x - bx).ceil().max(m) as usize;
        let u1 = (f.h.x + bx).floor().min(w - 1.0 - m) as usize;
        let v0 = (f.h.y - by).ceil().max(m) as usize;
        let v1 = (f.h.y + by).floor().min(h - 1.0 - m) as usize;
        let (patch, norm) = match warped {
            Some(norm) => (&self.warped[..], norm),
            None => (&self.patches[f.slot * area..(f.slot + 1) * area], f.norm),
        };
        let mut best = (f32::NEG_INFINITY, 0usize, 0usize);
        for v in v0..=v1 {
            for u in u0..=u1 {
                let d = Vector2::new(u as f64 - f.h.x, v as f64 - f.h.y);
                if (d.transpose() * sinv * d)[0] > 9.0 {
                    continue;
                }
                let c = vision::zncc(image, u, v, half, patch, norm);
                if c > best.0 {
                    best = (c, u, v);
                }
            }
        }
        let (c, u, v) = best;
        let found = c >= self.params.zncc_threshold;
        let mut z = Vector2::new(u as f64, v as f64);
        if found {
            let sub = |cm: f32, c0: f32, cp: f32| {
                let den = cm - 2.0 * c0 + cp;
                if den < 0.0 {
                    (0.5 * (cm - cp) / den).clamp(-0.5, 0.5) as f64
                } else {
                    0.0
                }
            };
            let zn = |uu: usize, vv: usize| vision::zncc(image, uu, vv, half, patch, norm);
            z.x += sub(zn(u - 1, v), c, zn(u + 1, v));
            z.y += sub(zn(u, v - 1), c, zn(u, v + 1));
        }
        let frame = self.frame;
        let f = &mut self.features[i];
        f.attempts += 1;
        if found {
            f.matches += 1;
            f.found = true;
            f.inlier = true;
            f.z = z;
            f.last_matched = frame;
        }
        wide
    }

    fn measure(&mut self, image: &GrayImage, report: &mut FrameReport) {
        self.order.clear();
        for i in 0..self.features.len() {
            let f = &mut self.features[i];
            f.selected = false;
            f.found = false;
            f.inlier = false;
            self.predict_feature(i);
            if self.features[i].visible {
                self.order.push((self.features[i].s.determinant(), i));
            }
        }
        report.visible = self.order.len();
        self.order
            .sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let take = self.order.len().min(self.params.max_measured);
        for k in 0..take {
            let i = self.order[k].1;
            self.features[i].selected = true;
            let allow_wide = report.wide_searches < self.params.max_wide_searches;
            if self.search(image, i, allow_wide) {
                report.wide_searches += 1;
            }
        }
        report.searched = take;
        report.retired = self.innovation_test();
        let found = self.features.iter().filter(|f| f.found).count();
        if !(self.params.ransac && found >= 3) {
            report.matched = self.batch_update(report);
            return;
        }
        self.ransac_consensus();
        report.matched = self.batch_update(report);
        // Rescue: the matches outside the consensus, against the updated prediction.
        let mut rescued = 0;
        for i in 0..self.features.len() {
            let first = self.features[i].inlier;
            self.features[i].inlier = false;
            if !self.features[i].found || first {
                continue;
            }
            self.predict_feature(i);
            let f = &mut self.features[i];
            let nu = f.z - f.h;
            let ok = f.visible
                && f.s
                    .try_inverse()
                    .is_some_and(|si| (nu.transpose() * si * nu)[0] < CHI2_2DOF_95);
            if ok {
                f.inlier = true;
                rescued += 1;
            } else {
                f.found = false;
                f.matches -= 1;
                report.rejected += 1;
            }
        }
        if rescued > 0 {
            report.matched += self.batch_update(report);
        }
    }

    /// The innovation-sequence test ([`SlamParams::innovation_window`]) on this frame's
    /// matches: each match's whitened innovation joins its feature's ring; a feature whose
    /// full window is biased is flagged `retire` and its match dropped. The number retired.
    fn innovation_test(&mut self) -> usize {
        let window = self.params.innovation_window;
        if window == 0 {
            return 0;
        }
        let mut retired = 0;
        for f in self.features.iter_mut().filter(|f| f.found) {
            let nu = f.z - f.h;
            let a = f.s[(0, 0)].sqrt();
            let b = f.s[(1, 0)] / a;
            let c = (f.s[(1, 1)] - b * b).sqrt();
            let w0 = nu.x / a;
            let w = Vector2::new(w0, (nu.y - b * w0) / c);
            if !w.iter().all(|x| x.is_finite()) {
                continue;
            }
            f.innovations[f.innovation_next] = w;
            f.innovation_next = (f.innovation_next + 1) % window;
            f.innovation_count = (f.innovation_count + 1).min(window);
            if f.innovation_count < window {
                continue;
            }
            let sum: Vector2<f64> = f.innovations[..window].iter().sum();
            if sum.norm_squared() / window as f64 > self.params.innovation_bias_chi2 {
                f.retire = true;
                f.found = false;
                f.inlier = false;
                f.matches -= 1;
                retired += 1;
            }
        }
        retired
    }

    /// Ids of the features retired by the innovation-sequence test in the last
    /// [`Slam::step`] (deleted from the map).
    pub fn retired(&self) -> &[u64] {
        &self.retired
    }

    /// A xorshift64* draw (the filter's own seeded generator: runs are reproducible).
    fn next_random(&mut self) -> u64 {
        let mut x = self.rng;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.rng = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// The state after an EKF update with feature `i`'s match alone, in `xh` (the
    /// covariance is not touched); `false` if its innovation covariance is singular.
    fn hypothesis(&mut self, i: usize) -> bool {
        let n = self.n;
        let f = &self.features[i];
        let Some(sinv) = f.s.try_inverse() else {
            return false;
        };
        let w = sinv * (f.z - f.h);
        self.xh.rows_mut(0, n).copy_from(&self.x.rows(0, n));
        let ld = self.p.nrows();
        let p = self.p.as_slice();
        for k in 0..7 + f.dim() {
            let g = f.hcat[(0, k)] * w[0] + f.hcat[(1, k)] * w[1];
            if g == 0.0 {
                continue;
            }
            let c = f.index(k);
            for (x, pv) in self.xh.as_mut_slice()[..n]
                .iter_mut()
                .zip(&p[c * ld..c * ld + n])
            {
                *x += pv * g;
            }
        }
        let q = Vector4::new(self.xh[Q], self.xh[Q + 1], self.xh[Q + 2], self.xh[Q + 3]);
        let nq = q.norm();
        if !(nq > 0.0 && nq.is_finite()) {
            return false;
        }
        for k in 0..4 {
            self.xh[Q + k] = q[k] / nq;
        }
        true
    }

    /// Matches (flagged `found`) within the RANSAC threshold of their prediction from
    /// the state `xh`; with `mark`, flag them `inlier` and the others not.
    fn support(&mut self, mark: bool) -> usize {
        let cam = self.params.camera;
        let thr2 = self.params.ransac_threshold * self.params.ransac_threshold;
        let mut count = 0;
        for j in 0..self.features.len() {
            if !self.features[j].found {
                continue;
            }
            let ok = project_feature(&cam, &self.xh, &self.features[j])
                .is_some_and(|(h, _)| (self.features[j].z - h).norm_squared() <= thr2);
            count += usize::from(ok);
            if mark {
                self.features[j].inlier = ok;
            }
        }
        count
    }

    /// 1-point RANSAC: the largest consensus of the 1-point hypotheses, flagged `inlier`
    /// (the low-innovation inliers of Civera et al. 2010).
    fn ransac_consensus(&mut self) {
        let found = self.features.iter().filter(|f| f.found).count();
        let mut best = (0usize, usize::MAX);
        let mut budget = self.params.ransac_max_hypotheses;
        let mut k = 0;
        while k < budget {
            k += 1;
            let pick = (self.next_random() % found as u64) as usize;
            let Some(i) = self
                .features
                .iter()
                .enumerate()
                .filter(|(_, f)| f.found)
                .nth(pick)
                .map(|(i, _)| i)
            else {
                break;
            };
            if !self.hypothesis(i) {
                continue;
            }
            let s = self.support(false);
            if s > best.0 {
                best = (s, i);
                let eps = s as f64 / found as f64;
                if eps >= 1.0 {
                    break;
                }
                let need = ((0.01f64).ln() / (1.0 - eps).ln()).ceil();
                if need.is_finite() && need >= 1.0 {
                    budget = budget.min(need as usize);
                }
            }
        }
        if best.1 != usize::MAX && self.hypothesis(best.1) {
            self.support(true);
        }
    }

    /// One EKF update over the features flagged `inlier`; the number of features used.
    fn batch_update(&mut self, report: &mut FrameReport) -> usize {
        let n = self.n;
        let mut rows = 0;
        for fi in 0..self.features.len() {
            if !self.features[fi].inlier {
                continue;
            }
            let f = &self.features[fi];
            let d = 7 + f.dim();
            let ldp = self.p.nrows();
            let ldh = self.pht.nrows();
            let (p, pht) = (self.p.as_slice(), self.pht.as_mut_slice());
            for a in 0..2 {
                let out = &mut pht[(rows + a) * ldh..(rows + a) * ldh + n];
                out.fill(0.0);
                for k in 0..d {
                    let h = f.hcat[(a, k)];
                    if h == 0.0 {
                        continue;
                    }
                    let c = f.index(k);
                    for (o, pv) in out.iter_mut().zip(&p[c * ldp..c * ldp + n]) {
                        *o += pv * h;
                    }
                }
            }
            self.nu[rows] = f.z.x - f.h.x;
            self.nu[rows + 1] = f.z.y - f.h.y;
            rows += 2;
        }
        if rows == 0 {
            return 0;
        }
        let var = self.params.sigma_pixel * self.params.sigma_pixel;
        let mut r0 = 0;
        for fi in 0..self.features.len() {
            let f = &self.features[fi];
            if !f.inlier {
                continue;
            }
            let d = 7 + f.dim();
            for a in 0..2 {
                for c in 0..rows {
                    let mut s = 0.0;
                    for k in 0..d {
                        s += f.hcat[(a, k)] * self.pht[(f.index(k), c)];
                    }
                    self.s[(r0 + a, c)] = s + if r0 + a == c { var } else { 0.0 };
                }
            }
            r0 += 2;
        }
        report.update_failed |= !self.apply_update(rows);
        rows / 2
    }

    fn normalise_quaternion(&mut self) {
        let q = self.orientation();
        let nq = q.norm();
        if !(nq > 0.0 && nq.is_finite()) {
            return;
        }
        let qn = q / nq;
        let j = (Matrix4::identity() - qn * qn.transpose()) / nq;
        let n = self.n;
        for c in 0..n {
            let col = Vector4::new(
                self.p[(Q, c)],
                self.p[(Q + 1, c)],
                self.p[(Q + 2, c)],
                self.p[(Q + 3, c)],
            );
            let v = j * col;
            for k in 0..4 {
                self.p[(Q + k, c)] = v[k];
            }
        }
        for r in 0..n {
            let row = Vector4::new(
                self.p[(r, Q)],
                self.p[(r, Q + 1)],
                self.p[(r, Q + 2)],
                self.p[(r, Q + 3)],
            );
            let v = j * row;
            for k in 0..4 {
                self.p[(r, Q + k)] = v[k];
            }
        }
        for k in 0..4 {
            self.x[Q + k] = qn[k];
        }
    }

    /// `P <- (P + P^T) / 2`. Every off-diagonal block between the camera and a feature or
    /// two features is written symmetrically (mirrored by the update, both halves by the
    /// prediction, initialisation and conversion), so only the diagonal blocks (the camera's
    /// and each feature's own, computed as products) can differ from their transposes: they
    /// are the ones averaged (the same bits as averaging the whole matrix).
    fn symmetrise(&mut self) {
        let ld = self.p.nrows();
        let p = self.p.as_mut_slice();
        crate::dense::symmetrise_block(p, ld, 0, XV);
        for f in &self.features {
            crate::dense::symmetrise_block(p, ld, f.offset, f.dim());
        }
    }

    /// Remove `len` state entries from `start`, shifting the rest (in place).
    fn remove_block(&mut self, start: usize, len: usize) {
        let n = self.n;
        let m = n - len;
        // Column by column (memmoves, not element-wise indexing): the rows before the
        // block stay, the rows after it move up; the columns after it move left. Columns
        // are visited in increasing order, so a source column is read before it is written.
        let ld = self.p.nrows();
        let p = self.p.as_mut_slice();
        for j in 0..m {
            let sj = if j < start { j } else { j + len };
            let (dst, src) = (j * ld, sj * ld);
            if src != dst {
                p.copy_within(src..src + start, dst);
            }
            p.copy_within(src + start + len..src + n, dst + start);
        }
        self.x.as_mut_slice().copy_within(start + len..n, start);
        for f in &mut self.features {
            if f.offset > start {
                f.offset -= len;
            }
        }
        self.n = m;
    }

    fn convert_features(&mut self) -> usize {
        let r = self.position();
        let mut converted = 0;
        for fi in 0..self.features.len() {
            if self.features[fi].xyz {
                continue;
            }
            let o = self.features[fi].offset;
            let y = self.inverse_depth(o);
            let sr = self.p[(o + 5, o + 5)].max(0.0).sqrt();
            if y[5].is_nan()
                || y[5] <= 0.0
                || feature::linearity_index(&y, &r, sr) >= self.params.linearity_threshold
            {
                continue;
            }
            let (pt, j) = feature::to_xyz(&y);
            let n = self.n;
            for c in 0..n {
                for a in 0..3 {
                    let mut s = 0.0;
                    for k in 0..6 {
                        s += j[(a, k)] * self.p[(o + k, c)];
                    }
                    self.tmp[(a, c)] = s;
                }
            }
            let mut block = Matrix3::zeros();
            for a in 0..3 {
                for b in 0..3 {
                    let mut s = 0.0;
                    for k in 0..6 {
                        s += self.tmp[(a, o + k)] * j[(b, k)];
                    }
                    block[(a, b)] = s;
                }
            }
            for c in (0..n).filter(|c| *c < o || *c >= o + 6) {
                for a in 0..3 {
                    self.p[(o + a, c)] = self.tmp[(a, c)];
                    self.p[(c, o + a)] = self.tmp[(a, c)];
                }
            }
            for a in 0..3 {
                for b in 0..3 {
                    self.p[(o + a, o + b)] = block[(a, b)];
                }
                self.x[o + a] = pt[a];
            }
            self.remove_block(o + 3, 3);
            self.features[fi].xyz = true;
            converted += 1;
        }
        converted
    }

    fn manage_map(&mut self) -> usize {
        self.retired.clear();
        let mut deleted = 0;
        let mut i = 0;
        while i < self.features.len() {
            let f = &self.features[i];
            if f.retire
                || (f.attempts >= self.params.delete_after_attempts && 2 * f.matches < f.attempts)
            {
                if f.retire {
                    self.retired.push(f.id);
                }
                let (o, d, slot) = (f.offset, f.dim(), f.slot);
                self.features.remove(i);
                self.remove_block(o, d);
                self.free_slots.push(slot);
                deleted += 1;
            } else {
                i += 1;
            }
        }
        deleted
    }

    fn initialise_features(&mut self, image: &GrayImage, visible: usize) -> usize {
        let (gc, gr) = self.params.grid;
        let cam = self.params.camera;
        self.cells.fill(0);
        let (cw, ch) = (cam.width.div_ceil(gc), cam.height.div_ceil(gr));
        for f in &self.features {
            if f.visible {
                let c = (f.h.x as usize / cw).min(gc - 1);
                let r = (f.h.y as usize / ch).min(gr - 1);
                self.cells[r * gc + c] += 1;
            }
        }
        let ncell = gc * gr;
        let start = (self.frame as usize * 7) % ncell;
        self.made_room = 0;
        let mut added = 0;
        let mut visible = visible;
        for k in 0..ncell {
            if added >= self.params.max_new_per_frame || visible >= self.params.target_visible {
                break;
            }
            if self.features.len() >= self.params.max_features && !self.make_room() {
                break;
            }
            let cell = (start + k) % ncell;
            if self.cells[cell] != 0 {
                continue;
            }
            let (c, r) = (cell % gc, cell / gc);
            let rect = (c * cw, r * ch, (c + 1) * cw, (r + 1) * ch);
            let margin = self.params.patch_half + 3;
            let Some((u, v, score)) = vision::best_corner(image, rect, 2, margin, 2) else {
                continue;
            };
            if score < self.params.min_corner_score {
                continue;
            }
            let (lo, hi) = vision::structure_eigenvalues(image, u, v, self.params.patch_half);
            if lo.is_nan() || lo < self.params.min_patch_isotropy * hi {
                continue;
            }
            if self.add_feature(image, u, v) {
                self.cells[cell] += 1;
                added += 1;
                visible += 1;
            }
        }
        // The holes no new feature took, from the highest offset down (each removal
        // shifts only what lies after it).
        self.holes.sort_unstable();
        while let Some(o) = self.holes.pop() {
            self.remove_block(o, 6);
        }
        added
    }

    /// The map is full and the camera sees too few features: delete the feature not
    /// predicted in the image that was matched the fewest times (the least recently
    /// matched among equals), so that the view can be mapped. Well-matched features stay
    /// for loop closure; `false` if every feature is visible.
    fn make_room(&mut self) -> bool {
        let victim = self
            .features
            .iter()
            .enumerate()
            .filter(|(_, f)| !f.visible)
            .min_by_key(|(_, f)| (f.matches, f.last_matched))
            .map(|(i, _)| i);
        let Some(i) = victim else {
            return false;
        };
        let f = self.features.remove(i);
        if f.dim() == 6 {
            // Its block is reused by the next feature initialised (or removed at the end
            // of the frame).
            self.holes.push(f.offset);
        } else {
            self.remove_block(f.offset, f.dim());
        }
        self.free_slots.push(f.slot);
        self.made_room += 1;
        true
    }

    fn add_feature(&mut self, image: &GrayImage, u: usize, v: usize) -> bool {
        let cam = self.params.camera;
        let r = self.position();
        let q = self.orientation();
        let px = Vector2::new(u as f64, v as f64);
        let Some((y, dr, dq, dpx)) = feature::initialise(&cam, &r, &q, px, self.params.rho0) else {
            return false;
        };
        let Some(slot) = self.free_slots.pop() else {
            return false;
        };
        let half = self.params.patch_half;
        let area = (2 * half + 1) * (2 * half + 1);
        let norm = vision::store_patch(
            image,
            u,
            v,
            half,
            &mut self.patches[slot * area..(slot + 1) * area],
        );
        let big = 2 * half;
        let side = 2 * big + 1;
        let window = &mut self.windows[slot * side * side..(slot + 1) * side * side];
        let (w, h) = image.dims();
        for (k, out) in window.iter_mut().enumerate() {
            let x = (u + k % side).saturating_sub(big).min(w - 1);
            let y = (v + k / side).saturating_sub(big).min(h - 1);
            *out = image.data()[y * w + x] as f32;
        }
        let mut jx = SMatrix::<f64, 6, 7>::zeros();
        jx.fixed_view_mut::<6, 3>(0, 0).copy_from(&dr);
        jx.fixed_view_mut::<6, 4>(0, 3).copy_from(&dq);
        // In the block of a feature deleted to make room, or appended.
        let (o, reused) = match self.holes.pop() {
            Some(o) => (o, true),
            None => (self.n, false),
        };
        for c in (0..self.n).filter(|&c| c < o || c >= o + 6) {
            let col = SVector::<f64, 7>::from_fn(|k, _| self.p[(k, c)]);
            let v = jx * col;
            for a in 0..6 {
                self.p[(o + a, c)] = v[a];
                self.p[(c, o + a)] = v[a];
            }
        }
        let pcc = SMatrix::<f64, 7, 7>::from_fn(|a, b| self.p[(a, b)]);
        let var = self.params.sigma_pixel * self.params.sigma_pixel;
        let mut block = jx * pcc * jx.transpose() + dpx * dpx.transpose() * var;
        block[(5, 5)] += self.params.sigma_rho * self.params.sigma_rho;
        for a in 0..6 {
            for b in 0..6 {
                self.p[(o + a, o + b)] = block[(a, b)];
            }
            self.x[o + a] = y[a];
        }
        if !reused {
            self.n += 6;
        }
        self.features.push(Feature {
            id: self.next_id,
            xyz: false,
            offset: o,
            slot,
            norm,
            attempts: 0,
            matches: 0,
            visible: false,
            selected: false,
            found: false,
            inlier: false,
            last_matched: self.frame,
            first_pixel: px,
            first_position: r,
            first_orientation: q,
            h: px,
            z: px,
            innovations: [Vector2::zeros(); INNOVATION_WINDOW_MAX],
            innovation_count: 0,
            innovation_next: 0,
            retire: false,
            hcat: SMatrix::zeros(),
            s: Matrix2::identity(),
        });
        self.next_id += 1;
        true
    }
}
