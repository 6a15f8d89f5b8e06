//! Height rings (issue 11): the shape of the surface around a table entry, against the touch's
//! shape around its contact, to rank the first pass's candidates by more than the two
//! curvatures at one point (EXPERIMENTS.md, "Height rings").
//!
//! - *On the mesh*, for each table entry, the surface's height above the entry's tangent plane
//!   at a few radii and [`RING_ANGLES`] angles from its first principal direction
//!   ([`entry_rings`]).
//! - *On the touch*, where each half of each curve crosses each radius in the estimate's tangent
//!   plane: the height there and its angle from the estimate's first principal direction
//!   ([`touch_rings`]).
//! - *The score* of an entry ([`SideRings::score`]): the root mean square of the height
//!   differences less the plane fitted to them ("detrended": a site a little off the contact or
//!   a normal a little off only tilts the rings), at the two turns that match the principal
//!   directions, plus [`RING_MU`] × the curvature distance.

use nalgebra::{DMatrix, DVector};

use super::table::TableEntry;
use crate::geometry::mesh::Mesh;
use crate::touch::ContactEstimate;

/// Angles of a height ring: every 15°.
pub const RING_ANGLES: usize = 24;

/// The radii the recognition's rings are taken at, mm: they fit the method's touches of about
/// 24 mm (chosen on our own touches; EXPERIMENTS.md, "Height rings").
pub const RING_RADII_MM: [f64; 2] = [5.5, 11.0];

/// The weight `μ` (mm²) of the curvature distance `max(|Δk1|, |Δk2|)` added to the detrended
/// ring error (chosen on our own touches).
pub const RING_MU: f64 = 3.0;

/// The largest radius a ring may have, mm: heights are stored in whole micrometres in an `i16`,
/// and no height exceeds its radius.
pub const MAX_RING_RADIUS_MM: f64 = 30.0;

/// A stored height where neither ray along the normal meets the surface.
pub const RING_MISSING: i16 = i16::MIN;

/// Fewest ring samples a detrended error is taken over (a plane takes 3 of them).
const MIN_SAMPLES: usize = 6;

/// A stored height, mm; `None` where the ring misses the surface.
#[inline]
pub fn height(h: i16) -> Option<f64> {
    (h != RING_MISSING).then(|| f64::from(h) * 1e-3)
}

/// A height as stored: whole micrometres, [`RING_MISSING`] for none.
fn stored(z: Option<f64>) -> i16 {
    z.map_or(RING_MISSING, |z| (z * 1e3).round().clamp(f64::from(i16::MIN + 1), f64::from(i16::MAX)) as i16)
}

/// Every entry's height rings: the surface's height above the entry's tangent plane at `radii`
/// (mm, at most [`MAX_RING_RADIUS_MM`]) and [`RING_ANGLES`] angles from its first principal
/// direction, in the entry's frame (`dir1`, `n × dir1`, `n`), `radii.len() × RING_ANGLES`
/// heights per entry, radius by radius; [`RING_MISSING`] where neither ray along the normal
/// from the tangent plane meets the surface within the radius. Each is the nearer hit of the
/// two rays, so another sheet above or below (an ear over a back) is not taken for this one.
pub fn entry_rings(mesh: &Mesh, entries: &[TableEntry], radii: &[f64]) -> Vec<i16> {
    use rayon::prelude::*;
    let per = radii.len() * RING_ANGLES;
    let mut out = vec![RING_MISSING; entries.len() * per];
    out.par_chunks_mut(per.max(1)).zip(entries.par_iter()).for_each(|(ring, e)| {
        let n = e.normal;
        let Some(t1) = (e.dir1 - n * n.dot(&e.dir1)).try_normalize(1e-9) else { return };
        let t2 = n.cross(&t1);
        for (ri, &r) in radii.iter().enumerate() {
            for a in 0..RING_ANGLES {
                let theta = a as f64 * std::f64::consts::TAU / RING_ANGLES as f64;
                let q = e.point + (t1 * theta.cos() + t2 * theta.sin()) * r;
                let up = mesh.cast_ray(&q, &n).map(|h| h.t).filter(|&t| t <= r);
                let down = mesh.cast_ray(&q, &-n).map(|h| -h.t).filter(|&t| t >= -r);
                let z = match (up, down) {
                    (Some(u), Some(d)) => Some(if u <= -d { u } else { d }),
                    (u, d) => u.or(d),
                };
                ring[ri * RING_ANGLES + a] = stored(z);
            }
        }
    });
    out
}

/// One sample of a touch's rings: where a half of one curve crosses a radius of the tangent
/// plane, its angle from the estimate's first principal direction and its height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RingSample {
    /// Angle from `dir1`, radians.
    pub theta: f64,
    /// Which radius.
    pub radius: usize,
    /// Height above the tangent plane, mm (along the estimate's normal).
    pub z: f64,
}

/// The touch's ring samples in `estimate`'s frame: for each curve, each half of it and each
/// radius `r`, the height of the line `z = a + b ρ²` fitted by least squares to that half's data
/// points within 2 mm of `r` in the tangent plane, at `ρ = r` (a paraboloid's profile, so the
/// samples' uneven spread about `r` does not bias it), and their mean direction; none where
/// those points do not lie on both sides of `r`.
pub fn touch_rings(estimate: &ContactEstimate, radii: &[f64]) -> Vec<RingSample> {
    let mut out = Vec::new();
    for curve in 0..3u8 {
        for half in [-1.0f64, 1.0] {
            for (ri, &r) in radii.iter().enumerate() {
                let (mut cx, mut cy, mut below, mut above) = (0.0, 0.0, false, false);
                let mut fit = Vec::new();
                for (i, q) in estimate.local_points.iter().enumerate() {
                    let rho = q[0].hypot(q[1]);
                    if estimate.point_curve[i] != curve || estimate.point_arc[i] * half <= 0.0 || (rho - r).abs() > 2.0 || rho <= 0.0 {
                        continue;
                    }
                    (cx, cy) = (cx + q[0] / rho, cy + q[1] / rho);
                    below |= rho <= r;
                    above |= rho >= r;
                    fit.push((rho * rho, q[2]));
                }
                if !(below && above && fit.len() >= 2) {
                    continue;
                }
                let n = fit.len() as f64;
                let (mx, mz) = (fit.iter().map(|f| f.0).sum::<f64>() / n, fit.iter().map(|f| f.1).sum::<f64>() / n);
                let sxx: f64 = fit.iter().map(|f| (f.0 - mx) * (f.0 - mx)).sum();
                let sxz: f64 = fit.iter().map(|f| (f.0 - mx) * (f.1 - mz)).sum();
                let slope = if sxx > 0.0 { sxz / sxx } else { 0.0 };
                out.push(RingSample { theta: cy.atan2(cx), radius: ri, z: mz + slope * (r * r - mx) });
            }
        }
    }
    out
}

/// The entry's ring height under `sample` with the touch turned by `turn` ring angles about
/// the normal, interpolated linearly between angles; `None` over a miss.
#[inline]
pub fn ring_height_at(ring: &[i16], sample: &RingSample, turn: usize) -> Option<f64> {
    let step = std::f64::consts::TAU / RING_ANGLES as f64;
    let u = (sample.theta / step).rem_euclid(RING_ANGLES as f64) + turn as f64;
    let i0 = u.floor() as usize;
    let f = u - i0 as f64;
    let base = sample.radius * RING_ANGLES;
    let (a, b) = (height(ring[base + i0 % RING_ANGLES])?, height(ring[base + (i0 + 1) % RING_ANGLES])?);
    Some((1.0 - f) * a + f * b)
}

/// The root mean square of the height differences between a touch's ring samples and an
/// entry's rings ([`entry_rings`], one entry's `radii × RING_ANGLES`) with the touch turned by
/// `turn` ring angles about the normal, less the plane `a + b x + c y` fitted to them by least
/// squares, so that a site a little off the contact or a touch's normal a little off (both tilt
/// the rings) costs little. The plane's `a` also takes out the rings' common height: what is
/// left of the mean curvature is the difference between the two radii, which is why the score
/// adds the curvature. `basis` is [`detrend_basis`] of the samples; infinite where a sample
/// falls over a miss.
pub fn ring_error_detrended(ring: &[i16], samples: &[RingSample], basis: &DMatrix<f64>, turn: usize) -> f64 {
    let n = samples.len();
    if n < 4 {
        return f64::INFINITY;
    }
    let mut d = DVector::<f64>::zeros(n);
    for (k, s) in samples.iter().enumerate() {
        let Some(h) = ring_height_at(ring, s, turn) else { return f64::INFINITY };
        d[k] = s.z - h;
    }
    (residual_squared(basis, &d) / (n - 3) as f64).sqrt()
}

/// `|d|² − |Qᵀ d|²`: the squared length of what is left of `d` once the plane whose
/// orthonormal basis `Q` is ([`detrend_basis`]) is taken out, at least 0.
pub fn residual_squared(basis: &DMatrix<f64>, d: &DVector<f64>) -> f64 {
    (d.norm_squared() - (basis.transpose() * d).norm_squared()).max(0.0)
}

/// An orthonormal basis (`n × 3`) of the planes over `samples`: of the columns `1, x, y` at
/// each sample (the same planes for every turn about the normal, which only turns them), so
/// that [`residual_squared`] takes the best-fitting plane out of a vector over them. `None` for
/// fewer than four samples or ones on a line.
pub fn detrend_basis(samples: &[RingSample], radii: &[f64]) -> Option<DMatrix<f64>> {
    let n = samples.len();
    if n < 4 {
        return None;
    }
    let a = DMatrix::<f64>::from_fn(n, 3, |k, j| {
        let s = &samples[k];
        let r = radii[s.radius];
        [1.0, r * s.theta.cos(), r * s.theta.sin()][j]
    });
    // Samples on a line (or all at the contact) leave the plane's tilt across it free.
    let eigen = (a.transpose() * &a).symmetric_eigen().eigenvalues;
    if eigen.min() <= 1e-9 * eigen.max() {
        return None;
    }
    Some(a.qr().q())
}

/// One estimate's ring samples and their detrending basis: what scores an entry on that
/// estimate's side.
#[derive(Clone, Debug)]
pub struct SideRings {
    /// [`touch_rings`] of the estimate.
    pub samples: Vec<RingSample>,
    /// [`detrend_basis`] of the samples: `None` where too few or on a line (no score then).
    pub basis: Option<DMatrix<f64>>,
    radii: Vec<f64>,
    /// The basis by rows, one per sample (what [`SideRings::score`] reads).
    rows: Vec<[f64; 3]>,
    /// Per sample, at turn 0: where its radius's ring starts, the angle index of the ring
    /// height before it, and the weight of the one after ([`ring_height_at`]'s interpolation).
    at: Vec<(usize, usize, f64)>,
}

impl SideRings {
    /// The estimate's rings at `radii`.
    pub fn of(estimate: &ContactEstimate, radii: &[f64]) -> SideRings {
        SideRings::from_samples(touch_rings(estimate, radii), radii)
    }

    /// These samples at `radii` (their `radius` indexes it); no basis for fewer than
    /// [`MIN_SAMPLES`] or ones on a line.
    pub fn from_samples(samples: Vec<RingSample>, radii: &[f64]) -> SideRings {
        let basis = if samples.len() >= MIN_SAMPLES { detrend_basis(&samples, radii) } else { None };
        let rows = basis.as_ref().map_or_else(Vec::new, |q| (0..q.nrows()).map(|k| [q[(k, 0)], q[(k, 1)], q[(k, 2)]]).collect());
        let step = std::f64::consts::TAU / RING_ANGLES as f64;
        let at = samples
            .iter()
            .map(|s| {
                let u = (s.theta / step).rem_euclid(RING_ANGLES as f64);
                let i0 = u.floor() as usize;
                (s.radius * RING_ANGLES, i0, u - i0 as f64)
            })
            .collect();
        SideRings { samples, basis, radii: radii.to_vec(), rows, at }
    }

    /// Whether it scores entries at all.
    pub fn scores(&self) -> bool {
        self.basis.is_some()
    }

    /// An entry's score on this side: the detrended ring error ([`ring_error_detrended`]) at the
    /// better of the two turns that match the principal directions (`0` and half a turn), plus
    /// `mu × dk` (`dk` the curvature distance). Where the entry's rings miss the surface under
    /// some samples, the error is taken over the others, if at least [`MIN_SAMPLES`] are left
    /// and not on a line; infinite otherwise, and where this side has no basis.
    pub fn score(&self, ring: &[i16], dk: f64, mu: f64) -> f64 {
        if self.basis.is_none() {
            return f64::INFINITY;
        }
        let best = [0, RING_ANGLES / 2]
            .map(|t| self.detrended(ring, t).unwrap_or_else(|| self.error_over_defined(ring, t)))
            .into_iter()
            .fold(f64::INFINITY, f64::min);
        best + mu * dk
    }

    /// [`ring_error_detrended`] at `turn` with this side's basis, without allocating: `None`
    /// where a sample falls over a miss.
    fn detrended(&self, ring: &[i16], turn: usize) -> Option<f64> {
        let (mut dd, mut qd) = (0.0, [0.0f64; 3]);
        for (&(base, i0, f), (s, q)) in self.at.iter().zip(self.samples.iter().zip(&self.rows)) {
            let (i, j) = ((i0 + turn) % RING_ANGLES, (i0 + turn + 1) % RING_ANGLES);
            let d = s.z - ((1.0 - f) * height(ring[base + i])? + f * height(ring[base + j])?);
            dd += d * d;
            for c in 0..3 {
                qd[c] += q[c] * d;
            }
        }
        let left = (dd - qd.iter().map(|x| x * x).sum::<f64>()).max(0.0);
        Some((left / (self.samples.len() - 3) as f64).sqrt())
    }

    /// The detrended error at `turn` over the samples whose heights the rings have, by the
    /// plane's normal equations over them (the same residual as a basis of those samples would
    /// leave, [`detrend_basis`], without allocating one); infinite for fewer than
    /// [`MIN_SAMPLES`] or ones on a line.
    fn error_over_defined(&self, ring: &[i16], turn: usize) -> f64 {
        let (mut ata, mut atd, mut dd, mut n) = (nalgebra::Matrix3::<f64>::zeros(), nalgebra::Vector3::<f64>::zeros(), 0.0, 0usize);
        for (s, &(base, i0, f)) in self.samples.iter().zip(&self.at) {
            let (i, j) = ((i0 + turn) % RING_ANGLES, (i0 + turn + 1) % RING_ANGLES);
            let (Some(a), Some(b)) = (height(ring[base + i]), height(ring[base + j])) else { continue };
            let d = s.z - ((1.0 - f) * a + f * b);
            let r = self.radii[s.radius];
            let row = nalgebra::Vector3::new(1.0, r * s.theta.cos(), r * s.theta.sin());
            ata += row * row.transpose();
            atd += row * d;
            dd += d * d;
            n += 1;
        }
        if n < MIN_SAMPLES {
            return f64::INFINITY;
        }
        // As `detrend_basis` judges samples on a line.
        let eigen = ata.symmetric_eigen().eigenvalues;
        if eigen.min() <= 1e-9 * eigen.max() {
            return f64::INFINITY;
        }
        let Some(inv) = ata.try_inverse() else { return f64::INFINITY };
        ((dd - atd.dot(&(inv * atd))).max(0.0) / (n - 3) as f64).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rings of the paraboloid `z = (a x² + b y²) / 2` with its first principal direction
    /// along x, tilted by `z += t · x`, and missing where `missing` says.
    fn paraboloid_rings(a: f64, b: f64, tilt: f64, missing: impl Fn(usize, usize) -> bool) -> Vec<i16> {
        let mut out = Vec::new();
        for (ri, r) in RING_RADII_MM.iter().enumerate() {
            for k in 0..RING_ANGLES {
                let th = k as f64 * std::f64::consts::TAU / RING_ANGLES as f64;
                let (x, y) = (r * th.cos(), r * th.sin());
                out.push(stored((!missing(ri, k)).then_some(0.5 * (a * x * x + b * y * y) + tilt * x)));
            }
        }
        out
    }

    /// Samples of the same paraboloid, untilted, along six directions 60° apart, starting at
    /// `phase` (radians), at both radii.
    fn samples(a: f64, b: f64, phase: f64) -> Vec<RingSample> {
        let mut out = Vec::new();
        for j in 0..6 {
            let th = phase + j as f64 * std::f64::consts::PI / 3.0;
            for (ri, r) in RING_RADII_MM.iter().enumerate() {
                let (x, y) = (r * th.cos(), r * th.sin());
                out.push(RingSample { theta: th, radius: ri, z: 0.5 * (a * x * x + b * y * y) });
            }
        }
        out
    }

    #[test]
    fn heights_are_stored_in_micrometres_and_a_miss_is_kept_apart() {
        assert_eq!(height(stored(Some(1.2344))), Some(1.234));
        assert_eq!(height(stored(Some(-10.9996))), Some(-11.0));
        assert_eq!(height(stored(None)), None);
        // Far past the range an i16 holds: clamped, never read as a miss.
        assert_eq!(height(stored(Some(-1e9))), Some(-32.767));
    }

    #[test]
    fn a_matching_shape_scores_its_curvature_term_alone_and_a_tilt_costs_nothing() {
        let (a, b) = (0.04, 0.01);
        // Samples on the grid's angles (phase 0), so that interpolation is exact.
        let side = SideRings::from_samples(samples(a, b, 0.0), &RING_RADII_MM);
        assert!(side.scores() && side.samples.len() == 12);
        let same = paraboloid_rings(a, b, 0.0, |_, _| false);
        assert!(side.score(&same, 0.0, RING_MU) < 2e-3, "{}", side.score(&same, 0.0, RING_MU));
        assert!((side.score(&same, 0.01, RING_MU) - 0.03).abs() < 2e-3);
        // A tilted copy (a normal a little off) is detrended away.
        let tilted = paraboloid_rings(a, b, 0.05, |_, _| false);
        assert!(side.score(&tilted, 0.0, RING_MU) < 2e-3);
        // The principal directions swapped (a quarter turn, not a seeded one) score far worse.
        let swapped = paraboloid_rings(b, a, 0.0, |_, _| false);
        assert!(side.score(&swapped, 0.0, RING_MU) > 0.3, "{}", side.score(&swapped, 0.0, RING_MU));
        // Half a turn is a seeded turn: the paraboloid is symmetric under it.
        let half = SideRings::from_samples(samples(a, b, std::f64::consts::PI), &RING_RADII_MM);
        assert!(half.score(&same, 0.0, RING_MU) < 2e-3);
    }

    #[test]
    fn the_score_without_allocating_is_the_detrended_error_of_the_study() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for trial in 0..20 {
            let phase = rng.random_range(0.0..std::f64::consts::TAU);
            let mut samples = samples(0.03, -0.01, phase);
            for s in &mut samples {
                s.z += rng.random_range(-0.2..0.2);
            }
            let side = SideRings::from_samples(samples, &RING_RADII_MM);
            let q = side.basis.clone().unwrap();
            let ring: Vec<i16> = (0..2 * RING_ANGLES).map(|_| stored(Some(rng.random_range(-3.0..3.0)))).collect();
            for turn in [0, 5, RING_ANGLES / 2, RING_ANGLES - 1] {
                let (fast, study) = (side.detrended(&ring, turn).unwrap(), ring_error_detrended(&ring, &side.samples, &q, turn));
                assert!((fast - study).abs() <= 1e-9 * (1.0 + study), "trial {trial} turn {turn}: {fast} against {study}");
            }
        }
    }

    #[test]
    fn the_score_over_the_defined_samples_is_the_detrended_error_over_them() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for trial in 0..20 {
            let mut samples = samples(0.02, 0.01, rng.random_range(0.0..std::f64::consts::TAU));
            for s in &mut samples {
                s.z += rng.random_range(-0.2..0.2);
            }
            let side = SideRings::from_samples(samples, &RING_RADII_MM);
            // The outer ring misses at four of its angles, under one to three of the samples.
            let ring: Vec<i16> = (0..2 * RING_ANGLES)
                .map(|k| {
                    if k >= RING_ANGLES && [1, 2, 9, 20].contains(&(k - RING_ANGLES)) {
                        RING_MISSING
                    } else {
                        stored(Some(rng.random_range(-3.0..3.0)))
                    }
                })
                .collect();
            let turn = 3;
            let kept: Vec<RingSample> = side.samples.iter().copied().filter(|s| ring_height_at(&ring, s, turn).is_some()).collect();
            assert!(kept.len() >= MIN_SAMPLES && kept.len() < side.samples.len(), "trial {trial}: {} kept", kept.len());
            let q = detrend_basis(&kept, &RING_RADII_MM).unwrap();
            let study = ring_error_detrended(&ring, &kept, &q, turn);
            let fast = side.error_over_defined(&ring, turn);
            assert!((fast - study).abs() <= 1e-9 * (1.0 + study), "trial {trial}: {fast} against {study}");
        }
    }

    #[test]
    fn rings_that_miss_under_some_samples_are_scored_over_the_others_or_not_at_all() {
        let (a, b) = (0.04, 0.01);
        let side = SideRings::from_samples(samples(a, b, 0.0), &RING_RADII_MM);
        // The outer ring misses over one sample's angle: scored over the other 11.
        let one = paraboloid_rings(a, b, 0.0, |ri, k| ri == 1 && k == 4);
        assert!(ring_error_detrended(&one, &side.samples, side.basis.as_ref().unwrap(), 0).is_infinite());
        assert!(side.score(&one, 0.0, RING_MU) < 2e-3);
        // The outer ring missing everywhere leaves the 6 inner samples, enough; the inner one
        // too leaves none.
        let outer = paraboloid_rings(a, b, 0.0, |ri, _| ri == 1);
        assert!(side.score(&outer, 0.0, RING_MU) < 2e-3);
        let none = paraboloid_rings(a, b, 0.0, |_, _| true);
        assert!(side.score(&none, 0.0, RING_MU).is_infinite());
        // Too few samples: no basis, no score.
        let few = SideRings::from_samples(samples(a, b, 0.0)[..5].to_vec(), &RING_RADII_MM);
        assert!(!few.scores() && few.score(&one, 0.0, RING_MU).is_infinite());
    }
}
