//! Lists of vertex or triangle numbers, two bytes each when every one is below 65,536 (ours,
//! issue 11). A mesh's triangles ([`crate::geometry::mesh::Triangles`]), its vertex → faces
//! lists, its BVH's triangle order ([`crate::geometry::face_bvh`]) and the nearest-vertex
//! grid's candidates ([`crate::geometry::near_grid`]) keep their numbers here: the numbers read
//! back are the ones put in, so nothing computed from them changes, and a mesh of at most
//! 65,536 vertices (or triangles, for the lists of triangles) keeps them in half the bytes.

use std::ops::Range;

/// Numbers of vertices or triangles (see the module documentation). Two lists are equal when
/// their numbers and their width are (a round trip keeps the width); [`Indices::to_vec`]
/// compares the numbers alone.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Indices {
    /// Every number below 65,536.
    Narrow(#[serde(with = "crate::io::le_array")] Vec<u16>),
    /// Any number.
    Wide(#[serde(with = "crate::io::le_array")] Vec<u32>),
}

/// A run of an [`Indices`] ([`Indices::slice`]), at its width.
#[derive(Clone, Copy, Debug)]
pub enum IndexSlice<'a> {
    /// Two bytes a number.
    Narrow(&'a [u16]),
    /// Four bytes a number.
    Wide(&'a [u32]),
}

impl Indices {
    /// `ids`, each below `bound` (the vertices or triangles they count): two bytes each when
    /// `bound` is at most 65,536 and every number fits them, four otherwise.
    pub fn of(ids: Vec<u32>, bound: usize) -> Indices {
        if bound <= 1 << 16 && ids.iter().all(|&v| v <= u32::from(u16::MAX)) {
            Indices::Narrow(ids.iter().map(|&v| v as u16).collect())
        } else {
            Indices::Wide(ids)
        }
    }

    /// `ids` at this list's width (they fit it: they come from it).
    pub fn like(&self, ids: Vec<u32>) -> Indices {
        match self {
            Indices::Narrow(_) => Indices::Narrow(ids.iter().map(|&v| v as u16).collect()),
            Indices::Wide(_) => Indices::Wide(ids),
        }
    }

    /// How many numbers.
    pub fn len(&self) -> usize {
        match self {
            Indices::Narrow(v) => v.len(),
            Indices::Wide(v) => v.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number `i`; `i` must be below [`Indices::len`].
    #[inline]
    pub fn at(&self, i: usize) -> u32 {
        match self {
            Indices::Narrow(v) => u32::from(v[i]),
            Indices::Wide(v) => v[i],
        }
    }

    /// Numbers `r` (within [`Indices::len`]).
    #[inline]
    pub fn slice(&self, r: Range<usize>) -> IndexSlice<'_> {
        match self {
            Indices::Narrow(v) => IndexSlice::Narrow(&v[r]),
            Indices::Wide(v) => IndexSlice::Wide(&v[r]),
        }
    }

    /// Every number, in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = u32> + '_ {
        (0..self.len()).map(|i| self.at(i))
    }

    /// The numbers in four bytes each.
    pub fn to_vec(&self) -> Vec<u32> {
        self.iter().collect()
    }

    /// Bytes a number: 2 or 4.
    pub fn width(&self) -> usize {
        match self {
            Indices::Narrow(_) => 2,
            Indices::Wide(_) => 4,
        }
    }

    /// The largest number, `None` if there is none.
    pub fn max(&self) -> Option<u32> {
        match self {
            Indices::Narrow(v) => v.iter().max().map(|&x| u32::from(x)),
            Indices::Wide(v) => v.iter().max().copied(),
        }
    }

    /// The bytes the numbers take.
    pub fn heap_bytes(&self) -> usize {
        self.len() * self.width()
    }
}

impl<'a> IndexSlice<'a> {
    /// How many numbers.
    #[inline]
    pub fn len(&self) -> usize {
        match self {
            IndexSlice::Narrow(v) => v.len(),
            IndexSlice::Wide(v) => v.len(),
        }
    }

    /// Whether there are none.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The first number, `None` if there is none.
    #[inline]
    pub fn first(&self) -> Option<u32> {
        match self {
            IndexSlice::Narrow(v) => v.first().map(|&x| u32::from(x)),
            IndexSlice::Wide(v) => v.first().copied(),
        }
    }

    /// Each number in order to `visit`, the width matched once (a query's inner loop).
    #[inline]
    pub fn for_each(self, mut visit: impl FnMut(u32)) {
        match self {
            IndexSlice::Narrow(v) => v.iter().for_each(|&x| visit(u32::from(x))),
            IndexSlice::Wide(v) => v.iter().for_each(|&x| visit(x)),
        }
    }

    /// Every number, in order.
    pub fn iter(self) -> impl ExactSizeIterator<Item = u32> + 'a {
        (0..self.len()).map(move |i| match self {
            IndexSlice::Narrow(v) => u32::from(v[i]),
            IndexSlice::Wide(v) => v[i],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_take_two_bytes_below_65536_and_read_back_the_same() {
        let ids = vec![0, 65_535, 7, 3];
        let narrow = Indices::of(ids.clone(), 65_536);
        assert!(matches!(narrow, Indices::Narrow(_)));
        assert_eq!((narrow.heap_bytes(), narrow.width(), narrow.len()), (8, 2, 4));
        assert_eq!(narrow.to_vec(), ids);
        assert_eq!((narrow.at(1), narrow.max()), (65_535, Some(65_535)));
        let wide = Indices::of(ids.clone(), 65_537);
        assert!(matches!(wide, Indices::Wide(_)), "a bound above 65,536 keeps four bytes");
        assert_eq!(wide.heap_bytes(), 16);
        assert_eq!(narrow.to_vec(), wide.to_vec(), "the same numbers at either width");
        assert_ne!(narrow, wide, "but not the same list: a round trip keeps the width");
        assert_ne!(narrow, Indices::of(vec![0, 65_535, 7, 2], 65_536));
        // A number that does not fit two bytes keeps four, whatever the bound says: never a
        // silent truncation.
        assert_eq!(Indices::of(vec![70_000], 10).to_vec(), vec![70_000]);
        let like = narrow.like(vec![9, 8]);
        assert_eq!((like.width(), like.to_vec()), (2, vec![9, 8]));
        assert_eq!(wide.like(vec![9, 8]).width(), 4);
        assert_eq!(Indices::of(Vec::new(), 0).max(), None);
    }

    #[test]
    fn a_slice_reads_its_run_at_either_width() {
        for ids in [Indices::of(vec![5, 6, 7, 8, 9], 10), Indices::of(vec![5, 6, 7, 8, 9], 1 << 20)] {
            let s = ids.slice(1..4);
            assert_eq!((s.len(), s.first(), s.is_empty()), (3, Some(6), false));
            assert_eq!(s.iter().collect::<Vec<_>>(), vec![6, 7, 8]);
            let mut seen = Vec::new();
            s.for_each(|x| seen.push(x));
            assert_eq!(seen, vec![6, 7, 8]);
            assert_eq!(ids.slice(2..2).first(), None);
        }
    }
}
