//! A mesh's triangles (ours, issue 11): three vertex indices each, kept in two bytes an index
//! when the mesh has at most 65,536 vertices (every scan of `../shared/meshes` and every
//! bundled model), in four otherwise. Half the bytes of the triangles, a sixth of a mesh's
//! geometry; the indices read back are the same, so nothing computed from them changes. The
//! numbers themselves are an [`Indices`], three a triangle.

use crate::geometry::indices::Indices;

/// The triangles of a mesh (see the module documentation): their corners, three numbers a
/// triangle, one after another. Two are equal when their indices are, whatever their width.
#[derive(Clone, Debug)]
pub struct Triangles(Indices);

impl PartialEq for Triangles {
    fn eq(&self, other: &Triangles) -> bool {
        self.len() == other.len() && self.iter().eq(other.iter())
    }
}

impl Triangles {
    /// `triangles` over a mesh of `n_vertices` vertices (every index below it), two bytes an
    /// index when they fit.
    pub fn of(triangles: Vec<[u32; 3]>, n_vertices: usize) -> Triangles {
        Triangles(Indices::of(triangles.into_iter().flatten().collect(), n_vertices))
    }

    /// Triangle `f`'s corners; `f` must be below [`Triangles::len`].
    #[inline]
    pub fn at(&self, f: usize) -> [u32; 3] {
        match &self.0 {
            Indices::Narrow(t) => {
                let c = &t[3 * f..3 * f + 3];
                [u32::from(c[0]), u32::from(c[1]), u32::from(c[2])]
            }
            Indices::Wide(t) => {
                let c = &t[3 * f..3 * f + 3];
                [c[0], c[1], c[2]]
            }
        }
    }

    /// Triangle `f`'s corners, `None` past the last triangle.
    pub fn get(&self, f: usize) -> Option<[u32; 3]> {
        (f < self.len()).then(|| self.at(f))
    }

    /// How many triangles.
    pub fn len(&self) -> usize {
        self.0.len() / 3
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every triangle's corners, in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = [u32; 3]> + '_ {
        (0..self.len()).map(|f| self.at(f))
    }

    /// The triangles with four-byte indices.
    pub fn to_vec(&self) -> Vec<[u32; 3]> {
        self.iter().collect()
    }

    /// Bytes an index: 2 or 4.
    pub fn width(&self) -> usize {
        self.0.width()
    }

    /// The bytes the indices take.
    pub fn heap_bytes(&self) -> usize {
        self.0.heap_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangles_take_two_bytes_an_index_up_to_65536_vertices_and_read_back_the_same() {
        let t = vec![[0, 1, 2], [65_535, 3, 1]];
        let narrow = Triangles::of(t.clone(), 65_536);
        assert_eq!(narrow.width(), 2);
        assert_eq!(narrow.heap_bytes(), 12);
        assert_eq!(narrow.to_vec(), t);
        assert_eq!(narrow.at(1), [65_535, 3, 1]);
        assert_eq!(narrow.get(2), None);
        let wide = Triangles::of(vec![[0, 1, 65_536]], 65_537);
        assert_eq!(wide.width(), 4);
        assert_eq!(wide.heap_bytes(), 12);
        assert_eq!(wide.at(0), [0, 1, 65_536]);
        assert_eq!(narrow, Triangles::of(t, 1 << 20), "equal by their indices, whatever their width");
        assert_ne!(narrow, Triangles::of(vec![[0, 1, 2], [65_535, 3, 2]], 65_536));
    }
}
