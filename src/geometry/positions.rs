//! A mesh's vertex positions and normals in single precision (ours, issue 11): half the bytes
//! of f64, read back into f64 for every computation.
//!
//! A position is an f32 offset from an origin of the whole mesh, so its precision follows the
//! mesh's size, not its distance from the frame's origin: the origin is a multiple of `q`,
//! the smallest power of two at least the mesh's extent, nearest the box's centre (0 for a
//! mesh around the frame's origin), and every offset is within `q`, so a position is within
//! `q · 2⁻²⁴` of the input (under 10⁻⁵ mm for a 150 mm object; the noise of a touch is 10⁴
//! times that). A mesh is rounded once, when it is built ([`Positions::round`]); everything
//! derived from it (normals, tables, grids, bounds) is computed from the rounded positions,
//! and the model cache stores the offsets themselves, so a mesh read back is the one built.
//! Unit normals are stored as f32 too (their length is 1 within 10⁻⁷).

use nalgebra::{Point3, Vector3};

/// Positions read by index in f64 arithmetic, however they are stored: a mesh's [`Positions`],
/// or a slice of f64 points (the tests, a mesh's triangles before they are indexed).
pub trait VertexPositions: Sync {
    /// How many there are.
    fn count(&self) -> usize;
    /// Position `i` (mm); `i` below [`VertexPositions::count`].
    fn at(&self, i: usize) -> Point3<f64>;
}

impl VertexPositions for [Point3<f64>] {
    fn count(&self) -> usize {
        self.len()
    }
    #[inline]
    fn at(&self, i: usize) -> Point3<f64> {
        self[i]
    }
}

impl VertexPositions for Vec<Point3<f64>> {
    fn count(&self) -> usize {
        self.len()
    }
    #[inline]
    fn at(&self, i: usize) -> Point3<f64> {
        self[i]
    }
}

/// A mesh's vertex positions: f32 offsets from one f64 origin (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct Positions {
    origin: Vector3<f64>,
    offsets: Vec<[f32; 3]>,
}

impl VertexPositions for Positions {
    fn count(&self) -> usize {
        self.offsets.len()
    }
    #[inline]
    fn at(&self, i: usize) -> Point3<f64> {
        let o = self.offsets[i];
        Point3::new(self.origin.x + f64::from(o[0]), self.origin.y + f64::from(o[1]), self.origin.z + f64::from(o[2]))
    }
}

impl Positions {
    /// The origin for points spanning the box `lo`–`hi`: the multiple of `q` nearest its centre,
    /// `q` the smallest power of two at least its largest side.
    fn origin_of(lo: Point3<f64>, hi: Point3<f64>) -> Vector3<f64> {
        let extent = (hi - lo).amax().max(f64::MIN_POSITIVE);
        let q = 2f64.powi(extent.log2().ceil() as i32);
        nalgebra::center(&lo, &hi).coords.map(|c| (c / q).round() * q)
    }

    /// `points` rounded to a mesh's precision. The points must be finite and within
    /// [`crate::geometry::MAX_COORDINATE_MM`] (a mesh's build checks that first), so that no
    /// offset overflows an f32.
    pub fn round(points: &[Point3<f64>]) -> Positions {
        let Some(&first) = points.first() else {
            return Positions { origin: Vector3::zeros(), offsets: Vec::new() };
        };
        let (lo, hi) = points.iter().fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
        let origin = Self::origin_of(lo, hi);
        let offsets = points.iter().map(|p| [(p.x - origin.x) as f32, (p.y - origin.y) as f32, (p.z - origin.z) as f32]).collect();
        Positions { origin, offsets }
    }

    /// Positions of these parts (read back from the model cache), if every number is finite.
    pub fn from_parts(origin: [f64; 3], offsets: Vec<[f32; 3]>) -> Option<Positions> {
        let finite = origin.iter().all(|c| c.is_finite()) && offsets.iter().flatten().all(|c| c.is_finite());
        finite.then(|| Positions { origin: Vector3::from(origin), offsets })
    }

    /// The origin the offsets are from, mm.
    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    /// The offsets from [`Positions::origin`], mm.
    pub fn offsets(&self) -> &[[f32; 3]] {
        &self.offsets
    }

    /// These positions' offsets picked by `keep` (indices into them), in that order, from the
    /// same origin.
    pub fn pick(&self, keep: &[u32]) -> Positions {
        Positions { origin: self.origin, offsets: keep.iter().map(|&i| self.offsets[i as usize]).collect() }
    }

    /// How many there are.
    pub fn len(&self) -> usize {
        self.offsets.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.offsets.is_empty()
    }

    /// Position `i`, if there is one.
    pub fn get(&self, i: usize) -> Option<Point3<f64>> {
        (i < self.offsets.len()).then(|| self.at(i))
    }

    /// Every position in order, f64.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Point3<f64>> + '_ {
        (0..self.offsets.len()).map(|i| self.at(i))
    }

    /// Every position in order, as f64 points.
    pub fn to_vec(&self) -> Vec<Point3<f64>> {
        self.iter().collect()
    }

    /// Bytes the positions hold.
    pub fn heap_bytes(&self) -> usize {
        std::mem::size_of_val(self.offsets.as_slice())
    }
}

/// A unit vector in f32.
pub fn unit_f32(n: &Vector3<f64>) -> [f32; 3] {
    [n.x as f32, n.y as f32, n.z as f32]
}

/// An f32 vector read back into f64.
#[inline]
pub fn widen(n: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mesh_near_the_frames_origin_keeps_its_f32_coordinates_and_a_far_one_its_precision() {
        // Around the frame's origin: the origin is 0 and a position is its f32 rounding.
        let near = [Point3::new(-70.1, 3.3, 0.123456789), Point3::new(70.2, -10.0, 5.0)];
        let p = Positions::round(&near);
        assert_eq!(p.origin(), Vector3::zeros());
        assert_eq!(p.at(0), Point3::new(f64::from(-70.1f32), f64::from(3.3f32), f64::from(0.123456789f64 as f32)));
        // 150 mm of object a kilometre out: the offsets keep it to 10⁻⁵ mm, where f32
        // coordinates would round to 0.06 mm.
        let far: Vec<Point3<f64>> = near.iter().map(|p| p + Vector3::new(1e6 - 100.0, -5e5, 2.5e5)).collect();
        let q = Positions::round(&far);
        for (i, x) in far.iter().enumerate() {
            assert!((q.at(i) - x).norm() < 1e-5, "{} against {x}", q.at(i));
        }
        assert!(((far[0].x as f32) as f64 - far[0].x).abs() > 1e-3, "f32 alone would not do");
        // The origin is a multiple of the power of two at least the extent (256 here).
        assert!(q.origin().iter().all(|c| (c / 256.0).fract() == 0.0), "{}", q.origin());
    }

    #[test]
    fn rounding_rounded_positions_again_changes_nothing() {
        let pts: Vec<Point3<f64>> = (0..200)
            .map(|i| Point3::new(12.0 + (i as f64 * 0.37).sin() * 40.0, 500.0 + i as f64 * 0.113, -3.0 - (i as f64).sqrt()))
            .collect();
        let once = Positions::round(&pts);
        let twice = Positions::round(&once.to_vec());
        assert_eq!(twice.to_vec(), once.to_vec());
        assert_eq!(once.pick(&[3, 1]).to_vec(), vec![once.at(3), once.at(1)]);
        assert_eq!(once.get(200), None);
        assert!(Positions::from_parts([0.0, f64::NAN, 0.0], vec![]).is_none());
        assert!(Positions::from_parts([0.0; 3], vec![[f32::INFINITY, 0.0, 0.0]]).is_none());
        assert_eq!(once.heap_bytes(), 200 * 12);
    }
}
