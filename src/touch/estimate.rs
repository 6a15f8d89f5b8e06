//! Local geometry at the contact point from the three data curves (method §2): per-curve
//! polynomial fits, the data normal, normal curvatures (Meusnier), principal curvatures and
//! directions (Euler), and the local frame in which the registration places the data.

use nalgebra::{DMatrix, DVector, Matrix3, Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::Touch;

/// Tuning of the estimation at the contact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateParams {
    /// Samples used on each side of the contact in each curve's fit (method §2: 6). `0` = all.
    pub half_window: usize,
    /// Degree of the polynomial fitted per curve (method §2: a parabola, 2).
    pub degree: usize,
    /// Noisier sensors get longer windows (ours): when the touch's measured noise `σ`
    /// ([`noise_sigma`]) exceeds this, mm, the half window grows to
    /// `⌈half_window · √(σ / noise_ref_mm)⌉` samples (`0` = fixed window). The default is the
    /// `σ` of the method's ±0.1 mm sensor, at which the 6-sample window was measured best.
    #[serde(default)]
    pub noise_ref_mm: f64,
    /// A touch with a curve of more samples than this is averaged down towards
    /// `coarse_points_per_curve` per curve (never sparser than `coarse_spacing_mm`) before the
    /// estimate and the registration
    /// ([`Touch::coarsened`], ours; `0` = never). The default is the most the method's touches
    /// have, 61 (its simulations), so that every touch sampled as the method's is taken as it
    /// is.
    #[serde(default = "default_max_points_per_curve")]
    pub max_points_per_curve: usize,
    /// How many samples per curve a denser touch is averaged down to, at most, where
    /// `coarse_spacing_mm` allows: the method's mesh touches' 21 by default. Fewer samples mean a longer six-sample fit window of less
    /// noisy points: a sphere's curvature from 1,201 samples at 0.02 mm and ±0.1 mm noise came
    /// out 1.5–2.4% off averaged to 21, 2–33% averaged to 61, 31–138% from 61 samples read at
    /// 0.4 mm (EXPERIMENTS.md, "Densely sampled touches averaged down").
    #[serde(default = "default_coarse_points_per_curve")]
    pub coarse_points_per_curve: usize,
    /// A denser touch's averaged samples are never farther apart than this, mm (`0`: no
    /// bound): the method's mesh touches' 1.2 mm, so that the six-sample window spans its
    /// ±7.2 mm on a curve of any length. Without it a 120 mm curve of 9,999 samples averaged to
    /// 21 fitted its parabolas over ±36 mm of a sphere of radius 33 mm.
    #[serde(default = "default_coarse_spacing_mm")]
    pub coarse_spacing_mm: f64,
}

fn default_coarse_spacing_mm() -> f64 {
    1.2
}

fn default_max_points_per_curve() -> usize {
    61
}

fn default_coarse_points_per_curve() -> usize {
    21
}

impl Default for EstimateParams {
    fn default() -> Self {
        EstimateParams {
            half_window: 6,
            degree: 2,
            noise_ref_mm: 0.06,
            max_points_per_curve: default_max_points_per_curve(),
            coarse_points_per_curve: default_coarse_points_per_curve(),
            coarse_spacing_mm: default_coarse_spacing_mm(),
        }
    }
}

impl EstimateParams {
    /// The method's estimation: a parabola over 6 samples on each side, whatever the noise and
    /// however many samples.
    pub fn method() -> EstimateParams {
        EstimateParams { noise_ref_mm: 0.0, max_points_per_curve: 0, ..EstimateParams::default() }
    }

    /// The touch the estimate and the registration use: `touch` itself, or averaged down
    /// when it is sampled more densely than `max_points_per_curve` ([`Touch::coarsened`]);
    /// and how many samples each point averages.
    pub fn coarsened<'a>(&self, touch: &'a Touch) -> (std::borrow::Cow<'a, Touch>, usize) {
        touch.coarsened(self.max_points_per_curve, self.coarse_points_per_curve, self.coarse_spacing_mm)
    }

    /// The half window used on a touch of measured noise `sigma_mm` (see `noise_ref_mm`).
    pub fn half_window_for(&self, sigma_mm: Option<f64>) -> usize {
        match sigma_mm {
            Some(sigma) if self.half_window > 0 && self.noise_ref_mm > 0.0 && sigma > self.noise_ref_mm => {
                let grown = (self.half_window as f64 * (sigma / self.noise_ref_mm).sqrt()).ceil();
                // Never wider than a whole curve can be (a window past both ends is all of it).
                if grown.is_finite() {
                    (grown.min(crate::touch::format::MAX_POINTS_PER_CURVE as f64) as usize).max(self.half_window)
                } else {
                    0
                }
            }
            _ => self.half_window,
        }
    }
}

/// What can go wrong estimating the contact geometry.
#[derive(Debug, thiserror::Error)]
pub enum EstimateError {
    /// A curve does not span a plane (all samples on one line or one point).
    #[error("curve {curve} is degenerate: its samples around the contact do not span a plane")]
    DegenerateCurve { curve: usize },
    /// The fit has fewer samples than coefficients.
    #[error("curve {curve} has {found} samples in its fitting window, a degree-{degree} fit needs {needed}")]
    TooFewSamples { curve: usize, found: usize, degree: usize, needed: usize },
    /// The three tangents do not determine the curvature (two curves run the same way).
    #[error("the three curves' tangents at the contact are too close to parallel to separate the principal curvatures")]
    ParallelTangents,
    /// Two curves run along one line at the contact (within [`MIN_CURVE_ANGLE_DEG`], either
    /// way along it): the curvature needs three directions, and with all three aligned the
    /// surface's normal is not determined either.
    #[error(
        "curves {first} and {second} run within {degrees:.2}° of one line at the contact: the curvature needs three directions across the surface (the method's planes are 60° apart)"
    )]
    AlignedCurves { first: usize, second: usize, degrees: f64 },
}

/// The smallest angle between two curves' tangent lines at the contact that an estimate
/// accepts, degrees ([`EstimateError::AlignedCurves`]). Noise of ±0.1 mm on a 1.2 mm spacing
/// turns the tangent of a fit by well under a degree; three curves laid within a degree or two of
/// one another (or one laid back along another) gave curvature uncertainties of 300 mm⁻¹ and
/// confident answers from what is one line of samples.
pub const MIN_CURVE_ANGLE_DEG: f64 = 3.0;

/// One data curve's fit at the contact.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct CurveFit {
    /// Unit tangent at the contact, data frame.
    pub tangent: Vector3<f64>,
    /// Unit normal of the curve's best-fit plane.
    pub plane_normal: Vector3<f64>,
    /// Curvature vector `κ N` at the contact, mm⁻¹.
    pub curvature_vector: Vector3<f64>,
    /// Signed normal curvature `−κ (N · n)`, convex positive.
    pub normal_curvature: f64,
    /// Standard deviation of `κ` implied by the fit residuals, mm⁻¹.
    pub curvature_sigma: f64,
    /// RMS residual of the fit, mm.
    pub residual_rms: f64,
}

/// Everything the recognition needs from a touch: contact, frame, principal curvatures, and the
/// data points in the local frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ContactEstimate {
    /// The contact point `p`, data frame.
    pub contact: Point3<f64>,
    /// Unit data normal `n` (towards the side touched from).
    pub normal: Vector3<f64>,
    /// Principal direction of `k1`, `u1`.
    pub dir1: Vector3<f64>,
    /// `u2 = n × u1`.
    pub dir2: Vector3<f64>,
    /// Larger principal curvature, mm⁻¹ (convex positive w.r.t. `normal`).
    pub k1: f64,
    /// Smaller principal curvature, mm⁻¹.
    pub k2: f64,
    /// Uncertainty of `k1`, `k2` propagated from the curve fits, mm⁻¹.
    pub curvature_sigma: f64,
    /// The three fits.
    pub fits: [CurveFit; 3],
    /// Per curve, the index of the contact sample.
    pub contact_indices: [usize; 3],
    /// Every data point in local coordinates `q = Rᵀ (p_i − p)`, `R = [u1 u2 n]`.
    pub local_points: Vec<[f64; 3]>,
    /// For each local point, its curve.
    pub point_curve: Vec<u8>,
    /// Signed arc length from the contact along the point's curve, mm.
    pub point_arc: Vec<f64>,
}

impl ContactEstimate {
    /// The local frame as a rotation `R = [u1 u2 n]` (local → data).
    pub fn data_from_local(&self) -> Matrix3<f64> {
        Matrix3::from_columns(&[self.dir1, self.dir2, self.normal])
    }

    /// The same estimate for the other side: `n → −n`, `(k1, k2) → (−k2, −k1)`, frame
    /// `(u2, u1, −n)`. A touch alone cannot tell which side the probe was on where the surface
    /// is saddle-shaped or concave, so recognition may try both.
    pub fn flipped(&self) -> ContactEstimate {
        let mut e = self.clone();
        e.normal = -self.normal;
        e.dir1 = self.dir2;
        e.dir2 = self.dir1;
        e.k1 = -self.k2;
        e.k2 = -self.k1;
        for f in &mut e.fits {
            f.normal_curvature = -f.normal_curvature;
        }
        e.local_points = self.local_points.iter().map(|q| [q[1], q[0], -q[2]]).collect();
        e
    }

    /// The normal of the plane fitted through every data point (data frame, oriented like
    /// `normal`): the touch's normal at the scale of its whole span. Where the curves cross a
    /// crease or a small feature, the normal from the three tangents at the contact is off,
    /// while this one is the patch's mean orientation, which a model's patch of the same size
    /// reproduces ([`crate::recognition::Model::patch_frame_at`]). `None` when the points are
    /// collinear.
    pub fn patch_normal(&self) -> Option<Vector3<f64>> {
        let n = self.local_points.len();
        if n < 3 {
            return None;
        }
        let mean: Vector3<f64> = self.local_points.iter().map(|q| Vector3::new(q[0], q[1], q[2])).sum::<Vector3<f64>>() / n as f64;
        let mut cov = Matrix3::zeros();
        for q in &self.local_points {
            let d = Vector3::new(q[0], q[1], q[2]) - mean;
            cov += d * d.transpose();
        }
        let eig = cov.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let (mid, top) = (eig.eigenvalues[order[1]], eig.eigenvalues[order[2]].abs().max(1e-300));
        if mid.is_nan() || mid <= 1e-12 * top {
            return None;
        }
        let local: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
        let n_data = (self.data_from_local() * local).try_normalize(1e-12)?;
        Some(if n_data.dot(&self.normal) < 0.0 { -n_data } else { n_data })
    }

    /// The same data with the local frame turned so that its normal is `normal` (unit, data
    /// frame): `u1` is the old one projected on the new tangent plane, and every local point is
    /// re-expressed. The curvatures are kept as estimated. `None` when `normal` is (nearly)
    /// along `u1` and `u2` at once, which a unit vector cannot be, or is not finite.
    pub fn with_normal(&self, normal: Vector3<f64>) -> Option<ContactEstimate> {
        let n = normal.try_normalize(1e-12)?;
        let u1 =
            (self.dir1 - n * n.dot(&self.dir1)).try_normalize(1e-6).or_else(|| (self.dir2 - n * n.dot(&self.dir2)).try_normalize(1e-6))?;
        let u2 = n.cross(&u1);
        let old = self.data_from_local();
        let new = Matrix3::from_columns(&[u1, u2, n]);
        let to_new = new.transpose() * old;
        let mut e = self.clone();
        e.normal = n;
        e.dir1 = u1;
        e.dir2 = u2;
        e.local_points = self
            .local_points
            .iter()
            .map(|q| {
                let l = to_new * Vector3::new(q[0], q[1], q[2]);
                [l.x, l.y, l.z]
            })
            .collect();
        Some(e)
    }

    /// The largest distance of a data point from the contact across the normal, mm (the
    /// touch's radius).
    pub fn span_radius_mm(&self) -> f64 {
        self.local_points.iter().map(|q| q[0].hypot(q[1])).fold(0.0, f64::max)
    }
}

/// Fits a polynomial `y = Σ a_k x^k` by least squares; returns the coefficients and their
/// covariance scale `(AᵀA)⁻¹` diagonal and the residual RMS.
fn polyfit(xs: &[f64], ys: &[f64], degree: usize) -> Option<(Vec<f64>, Vec<f64>, f64)> {
    let n = xs.len();
    let m = degree + 1;
    // Scale x to [-1, 1] for conditioning.
    let scale = xs.iter().fold(0.0f64, |a, x| a.max(x.abs())).max(1e-300);
    let a = DMatrix::from_fn(n, m, |i, k| (xs[i] / scale).powi(k as i32));
    let b = DVector::from_column_slice(ys);
    let ata = a.transpose() * &a;
    let inv = ata.clone().try_inverse()?;
    let coef_s = &inv * (a.transpose() * &b);
    let resid = &a * &coef_s - &b;
    let dof = (n as f64 - m as f64).max(1.0);
    let rms = (resid.norm_squared() / dof).sqrt();
    let coef: Vec<f64> = (0..m).map(|k| coef_s[k] / scale.powi(k as i32)).collect();
    let var: Vec<f64> = (0..m).map(|k| inv[(k, k)] / scale.powi(2 * k as i32)).collect();
    Some((coef, var, rms))
}

/// The touch's measurement noise, mm: the standard deviation of one coordinate of one sample,
/// estimated from the curves' fourth differences (ours). For samples `p_i = c(s_i) + e_i` at
/// even spacing `h` along a smooth curve, `Δ⁴p_i` is `h⁴ c⁗` (negligible at millimetre
/// spacing) plus `Σ_k C(4,k) (−1)^k e_(i+k)`, whose variance is `70 σ²` per coordinate for
/// independent noise of standard deviation `σ`. `None` when no curve has five samples.
pub fn noise_sigma(touch: &Touch) -> Option<f64> {
    const BINOMIAL: [f64; 5] = [1.0, -4.0, 6.0, -4.0, 1.0];
    let (mut sum, mut count) = (0.0, 0usize);
    for curve in &touch.curves {
        for w in curve.windows(5) {
            let d: Vector3<f64> = w.iter().zip(BINOMIAL).map(|(p, b)| p.coords * b).sum();
            sum += d.norm_squared();
            count += 1;
        }
    }
    (count > 0).then(|| (sum / (70.0 * 3.0 * count as f64)).sqrt())
}

/// Estimates the contact geometry of a touch (method §2). The normal is oriented towards the
/// convex side (mean curvature `>= 0`), the method's default.
///
/// A touch with curves of more than `max_points_per_curve` samples is first averaged down
/// ([`EstimateParams::coarsened`]): the estimate and every data point are then the coarsened touch's.
pub fn estimate_contact(touch: &Touch, params: &EstimateParams) -> Result<ContactEstimate, EstimateError> {
    estimate_coarsened(&params.coarsened(touch).0, params)
}

/// [`estimate_contact`] of a touch already averaged down ([`EstimateParams::coarsened`]), as
/// it is taken: for the callers that coarsen it themselves (the recognition, for its floor), so
/// that the work is not done twice.
pub fn estimate_coarsened(touch: &Touch, params: &EstimateParams) -> Result<ContactEstimate, EstimateError> {
    let p = touch.contact_point();
    let indices = touch.contact_indices();
    let params = &EstimateParams { half_window: params.half_window_for(noise_sigma(touch)), ..*params };
    let mut partial = Vec::with_capacity(3);
    for (ci, curve) in touch.curves.iter().enumerate() {
        partial.push(fit_curve(ci, curve, indices[ci], &p, params)?);
    }
    // Three directions, as lines (a curve laid back along another is the same line).
    for (first, second) in [(0, 1), (0, 2), (1, 2)] {
        // The fits' tangents are unit vectors.
        let cos = partial[first].tangent.dot(&partial[second].tangent).abs().min(1.0);
        let degrees = cos.acos().to_degrees();
        // A NaN (a tangent that is not a direction) is refused too.
        if degrees.is_nan() || degrees < MIN_CURVE_ANGLE_DEG {
            return Err(EstimateError::AlignedCurves { first, second, degrees });
        }
    }
    // Data normal: the direction least aligned with the three tangents (method §2.2).
    let mut scatter = Matrix3::zeros();
    for f in &partial {
        scatter += f.tangent * f.tangent.transpose();
    }
    let eig = scatter.symmetric_eigen();
    let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).ok_or(EstimateError::ParallelTangents)?;
    let mut n: Vector3<f64> = eig.eigenvectors.column(imin).into_owned();
    n = n.try_normalize(1e-300).ok_or(EstimateError::ParallelTangents)?;
    // The three curvature vectors should point against n on a convex patch.
    let mean_kvec: Vector3<f64> = partial.iter().map(|f| f.curvature_vector).sum();
    if mean_kvec.dot(&n) > 0.0 {
        n = -n;
    }
    let e1 = crate::geometry::any_perpendicular(&n);
    let e2 = n.cross(&e1);
    // Euler: κn_j = L cos²φ + 2M sinφ cosφ + N sin²φ.
    let mut a = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    let mut fits = [CurveFit {
        tangent: Vector3::zeros(),
        plane_normal: Vector3::zeros(),
        curvature_vector: Vector3::zeros(),
        normal_curvature: 0.0,
        curvature_sigma: 0.0,
        residual_rms: 0.0,
    }; 3];
    for (j, f) in partial.iter().enumerate() {
        let phi = f.tangent.dot(&e2).atan2(f.tangent.dot(&e1));
        let (s, c) = phi.sin_cos();
        a.set_row(j, &nalgebra::RowVector3::new(c * c, 2.0 * s * c, s * s));
        // Meusnier, convex positive.
        let kn = -f.curvature_vector.dot(&n);
        rhs[j] = kn;
        fits[j] = CurveFit { normal_curvature: kn, ..*f };
    }
    let inv = a.try_inverse().ok_or(EstimateError::ParallelTangents)?;
    if inv.norm() > 1e6 {
        return Err(EstimateError::ParallelTangents);
    }
    let lmn = inv * rhs;
    let (k1, k2, psi) = crate::geometry::principal_from_form(lmn[0], lmn[1], lmn[2]);
    let dir1 = (e1 * psi.cos() + e2 * psi.sin()).normalize();
    let dir2 = n.cross(&dir1);
    // Propagate each curve's curvature σ through the Euler solve (rows of inv weight the κn's).
    let sig = Vector3::new(fits[0].curvature_sigma, fits[1].curvature_sigma, fits[2].curvature_sigma);
    let lmn_sigma = inv.abs() * sig;
    let curvature_sigma = lmn_sigma.max();
    let r = Matrix3::from_columns(&[dir1, dir2, n]);
    let mut local_points = Vec::with_capacity(touch.n_points());
    let mut point_curve = Vec::with_capacity(touch.n_points());
    let mut point_arc = Vec::with_capacity(touch.n_points());
    for (ci, curve) in touch.curves.iter().enumerate() {
        let arcs = arc_lengths(curve, indices[ci]);
        for (q, s) in curve.iter().zip(arcs) {
            let l = r.transpose() * (q - p);
            local_points.push([l.x, l.y, l.z]);
            point_curve.push(ci as u8);
            point_arc.push(s);
        }
    }
    Ok(ContactEstimate {
        contact: p,
        normal: n,
        dir1,
        dir2,
        k1,
        k2,
        curvature_sigma,
        fits,
        contact_indices: indices,
        local_points,
        point_curve,
        point_arc,
    })
}

/// Signed arc length of every sample from sample `center`, along the polyline.
pub fn arc_lengths(curve: &[Point3<f64>], center: usize) -> Vec<f64> {
    let mut out = vec![0.0; curve.len()];
    for i in (center + 1)..curve.len() {
        out[i] = out[i - 1] + (curve[i] - curve[i - 1]).norm();
    }
    for i in (0..center).rev() {
        out[i] = out[i + 1] - (curve[i + 1] - curve[i]).norm();
    }
    out
}

fn fit_curve(ci: usize, curve: &[Point3<f64>], center: usize, p: &Point3<f64>, params: &EstimateParams) -> Result<CurveFit, EstimateError> {
    let (lo, hi) = if params.half_window == 0 {
        (0, curve.len() - 1)
    } else {
        (center.saturating_sub(params.half_window), center.saturating_add(params.half_window).min(curve.len() - 1))
    };
    let window = &curve[lo..=hi];
    let needed = params.degree + 2;
    if window.len() < needed {
        return Err(EstimateError::TooFewSamples { curve: ci, found: window.len(), degree: params.degree, needed });
    }
    // The curve's plane: least-variance direction of the window.
    let mean = window.iter().fold(Vector3::zeros(), |a, q| a + q.coords) / window.len() as f64;
    let mut cov = Matrix3::zeros();
    for q in window {
        let d = q.coords - mean;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    if eig.eigenvalues[order[1]] <= 1e-18 * eig.eigenvalues[order[2]].max(1e-300) {
        return Err(EstimateError::DegenerateCurve { curve: ci });
    }
    let m: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
    let chord = window[window.len() - 1] - window[0];
    let x_axis = (chord - m * m.dot(&chord)).try_normalize(1e-300).ok_or(EstimateError::DegenerateCurve { curve: ci })?;
    let y_axis = m.cross(&x_axis);
    let xs: Vec<f64> = window.iter().map(|q| (q - p).dot(&x_axis)).collect();
    let ys: Vec<f64> = window.iter().map(|q| (q - p).dot(&y_axis)).collect();
    let (coef, var, rms) = polyfit(&xs, &ys, params.degree).ok_or(EstimateError::DegenerateCurve { curve: ci })?;
    let d1 = coef.get(1).copied().unwrap_or(0.0);
    let d2 = 2.0 * coef.get(2).copied().unwrap_or(0.0);
    let w = (1.0 + d1 * d1).sqrt();
    let tangent = (x_axis + y_axis * d1) / w;
    let normal_dir = (y_axis - x_axis * d1) / w;
    let kappa_signed = d2 / (w * w * w);
    let curvature_sigma = 2.0 * rms * var.get(2).copied().unwrap_or(0.0).max(0.0).sqrt() / (w * w * w);
    Ok(CurveFit {
        tangent,
        plane_normal: m,
        curvature_vector: normal_dir * kappa_signed,
        normal_curvature: 0.0,
        curvature_sigma,
        residual_rms: rms,
    })
}

/// A rotation about `axis` by `angle` radians (convenience for callers building frames).
pub fn rotation_about(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    match nalgebra::Unit::try_new(*axis, 1e-300) {
        Some(u) => *Rotation3::from_axis_angle(&u, angle).matrix(),
        None => Matrix3::identity(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The window grows with the noise as `⌈h √(σ / σ_ref)⌉`, and never past the longest curve
    /// a touch may have, however large the measured noise (a window of `usize::MAX` overflowed
    /// its end's index).
    #[test]
    fn the_half_window_grows_with_the_noise_and_stays_within_a_curve() {
        let p = EstimateParams::default();
        assert_eq!(p.half_window_for(None), 6);
        assert_eq!(p.half_window_for(Some(0.01)), 6, "below the reference noise it is the default");
        assert_eq!(p.half_window_for(Some(0.24)), 12, "4× the reference noise doubles it");
        assert_eq!(p.half_window_for(Some(1e300)), crate::touch::format::MAX_POINTS_PER_CURVE);
        assert_eq!(p.half_window_for(Some(f64::INFINITY)), 0, "a noise that is not finite falls back to the whole curve");
        let curve: Vec<Point3<f64>> = (0..9).map(|i| Point3::new(i as f64, 0.01 * (i * i) as f64, 0.0)).collect();
        let wide = EstimateParams { half_window: usize::MAX, ..p };
        assert!(fit_curve(0, &curve, 4, &curve[4], &wide).is_ok(), "a window past both ends is the whole curve");
    }
}
