//! A mesh's triangles (ours, issue 11): three vertex indices each, kept in two bytes an index
//! when the mesh has at most 65,536 vertices (every scan of `../shared/meshes` and every
//! bundled model), in four otherwise. Half the bytes of the triangles, a sixth of a mesh's
//! geometry; the indices read back are the same, so nothing computed from them changes.

/// The triangles of a mesh (see the module documentation). Two are equal when their indices
/// are, whatever their width.
#[derive(Clone, Debug)]
pub enum Triangles {
    /// Every index below 65,536.
    Narrow(Vec<[u16; 3]>),
    /// Any index.
    Wide(Vec<[u32; 3]>),
}

impl Triangles {
    /// `triangles` over a mesh of `n_vertices` vertices (every index below it), two bytes an
    /// index when they fit.
    pub fn of(triangles: Vec<[u32; 3]>, n_vertices: usize) -> Triangles {
        if n_vertices <= 1 << 16 && triangles.iter().flatten().all(|&v| v <= u32::from(u16::MAX)) {
            Triangles::Narrow(triangles.iter().map(|t| t.map(|v| v as u16)).collect())
        } else {
            Triangles::Wide(triangles)
        }
    }

    /// Triangle `f`'s corners; `f` must be below [`Triangles::len`].
    #[inline]
    pub fn at(&self, f: usize) -> [u32; 3] {
        match self {
            Triangles::Narrow(t) => t[f].map(u32::from),
            Triangles::Wide(t) => t[f],
        }
    }

    /// Triangle `f`'s corners, `None` past the last triangle.
    pub fn get(&self, f: usize) -> Option<[u32; 3]> {
        (f < self.len()).then(|| self.at(f))
    }

    /// How many triangles.
    pub fn len(&self) -> usize {
        match self {
            Triangles::Narrow(t) => t.len(),
            Triangles::Wide(t) => t.len(),
        }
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

    /// The bytes the indices take.
    pub fn heap_bytes(&self) -> usize {
        match self {
            Triangles::Narrow(t) => std::mem::size_of_val(t.as_slice()),
            Triangles::Wide(t) => std::mem::size_of_val(t.as_slice()),
        }
    }
}

impl PartialEq for Triangles {
    fn eq(&self, other: &Triangles) -> bool {
        self.len() == other.len() && self.iter().eq(other.iter())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangles_take_two_bytes_an_index_up_to_65536_vertices_and_read_back_the_same() {
        let t = vec![[0, 1, 2], [65_535, 3, 1]];
        let narrow = Triangles::of(t.clone(), 65_536);
        assert!(matches!(narrow, Triangles::Narrow(_)));
        assert_eq!(narrow.heap_bytes(), 12);
        assert_eq!(narrow.to_vec(), t);
        assert_eq!(narrow.at(1), [65_535, 3, 1]);
        assert_eq!(narrow.get(2), None);
        let wide = Triangles::of(vec![[0, 1, 65_536]], 65_537);
        assert!(matches!(wide, Triangles::Wide(_)));
        assert_eq!(wide.heap_bytes(), 12);
        assert_eq!(wide.at(0), [0, 1, 65_536]);
        assert_eq!(narrow, Triangles::Wide(t), "equal by their indices, whatever their width");
        assert_ne!(narrow, Triangles::of(vec![[0, 1, 2], [65_535, 3, 2]], 65_536));
    }
}
