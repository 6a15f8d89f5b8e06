//! A built mesh as bytes, and back without parsing or rebuilding (ours, issue 11): the model
//! cache ([`crate::recognition::cache`]) keeps one per mesh file so that opening a database
//! reads arrays instead of parsing text and sorting edges.
//!
//! The bytes hold what [`Mesh::build`] derived, little-endian and length-prefixed: the
//! positions (the origin in f64 and the f32 offsets from it, [`crate::geometry::positions`]),
//! the triangles (u32 here, narrowed to u16 in memory where they fit: [`super::Triangles`])
//! and the vertex normals (f32), the vertex → faces adjacency, the mean edge length, the
//! triangles' cluster order of the BVH, and the warnings of the load that built it. The box is computed again from the positions. The k-d tree and the BVH's nodes are rebuilt from
//! them, which costs a few milliseconds and gives exactly the built ones (both are
//! deterministic functions of the points and the order).
//!
//! Reading checks everything a query relies on (every index in range, every offset table
//! non-decreasing and ending at its array's length, the order a permutation, every number
//! finite), so a file that passes its checksum but was written by something else is refused
//! with the reason, never a panic or a wrong answer.

use super::Mesh;
use crate::geometry::face_bvh::FaceBvh;
use crate::geometry::positions::Positions;

/// Appends little-endian values.
struct Writer(Vec<u8>);

impl Writer {
    fn u64(&mut self, x: u64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn f64s(&mut self, xs: impl IntoIterator<Item = f64>) {
        for x in xs {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn u32s(&mut self, xs: impl IntoIterator<Item = u32>) {
        for x in xs {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn f32_triples(&mut self, xs: &[[f32; 3]]) {
        self.u32s(xs.iter().flatten().map(|x| x.to_bits()));
    }
}

/// Reads little-endian values, each failure naming the part being read and the byte offset.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        match self.at.checked_add(n).filter(|&end| end <= self.bytes.len()) {
            Some(end) => {
                let s = &self.bytes[self.at..end];
                self.at = end;
                Ok(s)
            }
            None => Err(format!("truncated in {what} at byte {} ({n} more bytes needed, {} left)", self.at, self.bytes.len() - self.at)),
        }
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().map_err(|_| format!("truncated in {what}"))?))
    }
    /// A count of `size`-byte items that the rest of the bytes can hold.
    fn count(&mut self, size: usize, what: &str) -> Result<usize, String> {
        let at = self.at;
        let n = self.u64(what)?;
        let left = (self.bytes.len() - self.at) / size.max(1);
        usize::try_from(n)
            .ok()
            .filter(|&n| n <= left)
            .ok_or_else(|| format!("{what} at byte {at}: a count of {n} items of {size} bytes, but {left} fit in the rest"))
    }
    fn f64s(&mut self, n: usize, what: &str) -> Result<Vec<f64>, String> {
        let b = self.take(n.checked_mul(8).ok_or_else(|| format!("{what}: {n} numbers overflow"))?, what)?;
        Ok(b.chunks_exact(8).map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect())
    }
    fn u32s(&mut self, n: usize, what: &str) -> Result<Vec<u32>, String> {
        let b = self.take(n.checked_mul(4).ok_or_else(|| format!("{what}: {n} indices overflow"))?, what)?;
        Ok(b.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }
    /// `n` triples of finite f32, read straight into arrays.
    fn finite_f32_triples(&mut self, n: usize, what: &str) -> Result<Vec<[f32; 3]>, String> {
        let b = self.take(n.checked_mul(12).ok_or_else(|| format!("{what}: {n} triples overflow"))?, what)?;
        let f = |c: &[u8], at: usize| f32::from_le_bytes([c[at], c[at + 1], c[at + 2], c[at + 3]]);
        let out: Vec<[f32; 3]> = b.chunks_exact(12).map(|c| [f(c, 0), f(c, 4), f(c, 8)]).collect();
        // Every number finite unless some exponent is all ones: one pass without an exit first.
        if out.iter().flatten().fold(0u32, |any, x| any | u32::from(!x.is_finite())) == 0 {
            return Ok(out);
        }
        match out.iter().flatten().position(|x| !x.is_finite()) {
            Some(i) => Err(format!("{what}: number {i} is {}, not finite", out.as_flattened()[i])),
            None => Ok(out),
        }
    }
    /// `n` triples of u32, read straight into arrays.
    fn u32_triples(&mut self, n: usize, what: &str) -> Result<Vec<[u32; 3]>, String> {
        let b = self.take(n.checked_mul(12).ok_or_else(|| format!("{what}: {n} triples overflow"))?, what)?;
        let u = |c: &[u8], at: usize| u32::from_le_bytes([c[at], c[at + 1], c[at + 2], c[at + 3]]);
        Ok(b.chunks_exact(12).map(|c| [u(c, 0), u(c, 4), u(c, 8)]).collect())
    }
    fn finite_f64s(&mut self, n: usize, what: &str) -> Result<Vec<f64>, String> {
        let xs = self.f64s(n, what)?;
        // Every number finite unless some exponent is all ones: one pass without an exit first.
        if xs.iter().fold(0u64, |any, x| any | u64::from(!x.is_finite())) == 0 {
            return Ok(xs);
        }
        match xs.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(format!("{what}: number {i} is {}, not finite", xs[i])),
            None => Ok(xs),
        }
    }
}

/// Checks that `values` are all below `bound`.
fn in_range(values: &[u32], bound: usize, what: &str) -> Result<(), String> {
    // The maximum first (a loop without an exit, which the compiler vectorizes), the place
    // only when it is out of range.
    if values.iter().copied().max().is_none_or(|m| (m as usize) < bound) {
        return Ok(());
    }
    match values.iter().position(|&v| v as usize >= bound) {
        Some(i) => Err(format!("{what}: entry {i} is {}, at most {} allowed", values[i], bound.saturating_sub(1))),
        None => Ok(()),
    }
}

/// Checks a CSR offset table: `n + 1` entries from 0, non-decreasing, ending at `len`.
fn offsets(table: &[u32], n: usize, len: usize, what: &str) -> Result<(), String> {
    if table.len() != n + 1 || table.first() != Some(&0) || table.last().map(|&l| l as usize) != Some(len) {
        return Err(format!("{what}: {} offsets for {n} items of an array of {len} (want {} from 0 to {len})", table.len(), n + 1));
    }
    match table.windows(2).position(|w| w[0] > w[1]) {
        Some(i) => Err(format!("{what}: offset {} ({}) is below offset {i} ({})", i + 1, table[i + 1], table[i])),
        None => Ok(()),
    }
}

impl Mesh {
    /// The mesh and the warnings of the load that built it, as bytes ([`Mesh::from_stored`]
    /// reads them back).
    pub fn to_stored(&self, warnings: &[String]) -> Vec<u8> {
        let mut w = Writer(Vec::with_capacity(8 * 16 + 4 * (6 * self.vertices.len() + 7 * self.triangles.len() + self.vertices.len() + 1)));
        w.u64(warnings.len() as u64);
        for s in warnings {
            w.u64(s.len() as u64);
            w.0.extend_from_slice(s.as_bytes());
        }
        w.u64(self.vertices.len() as u64);
        w.u64(self.triangles.len() as u64);
        w.f64s(self.vertices.origin().iter().copied());
        w.f32_triples(self.vertices.offsets());
        w.u32s(self.triangles.iter().flatten());
        w.f32_triples(&self.vertex_normals);
        w.u32s(self.vertex_face_offsets.iter().copied());
        w.u32s(self.vertex_faces.iter());
        w.f64s([self.mean_edge_length]);
        w.u32s(self.faces.order().iter());
        w.0
    }

    /// Reads what [`Mesh::to_stored`] wrote: the mesh (its k-d tree and BVH rebuilt, no
    /// nearest-vertex grid yet) and the warnings of the load that built it, or why not.
    pub fn from_stored(bytes: &[u8]) -> Result<(Mesh, Vec<String>), String> {
        let mut r = Reader { bytes, at: 0 };
        let n_warnings = r.count(8, "the warnings")?;
        let mut warnings = Vec::with_capacity(n_warnings);
        for i in 0..n_warnings {
            let what = format!("warning {i}");
            let n = r.count(1, &what)?;
            let s = std::str::from_utf8(r.take(n, &what)?).map_err(|e| format!("{what}: not UTF-8 ({e})"))?;
            warnings.push(s.to_string());
        }
        let nv = r.count(24, "the vertex count")?;
        let nf = r.count(12, "the triangle count")?;
        if nv == 0 || nf == 0 || nv >= u32::MAX as usize || nf >= u32::MAX as usize {
            return Err(format!("{nv} vertices and {nf} triangles: a mesh has at least one of each and fewer than 2^32 - 1"));
        }
        let origin = r.finite_f64s(3, "the origin")?;
        let shifts = r.finite_f32_triples(nv, "the vertices")?;
        let vertices = Positions::from_parts([origin[0], origin[1], origin[2]], shifts).ok_or("the vertices: not finite")?;
        let triangles = r.u32_triples(nf, "the triangles")?;
        in_range(triangles.as_flattened(), nv, "the triangles")?;
        let vertex_normals = r.finite_f32_triples(nv, "the vertex normals")?;
        let vertex_face_offsets = r.u32s(nv + 1, "the vertex-face offsets")?;
        offsets(&vertex_face_offsets, nv, 3 * nf, "the vertex-face offsets")?;
        let vertex_faces = r.u32s(3 * nf, "the vertex faces")?;
        in_range(&vertex_faces, nf, "the vertex faces")?;
        let mean_edge_length = r.finite_f64s(1, "the mean edge length")?[0];
        if mean_edge_length <= 0.0 {
            return Err(format!("the mean edge length: {mean_edge_length} mm, not positive"));
        }
        let order = r.u32s(nf, "the BVH's triangle order")?;
        if r.at != bytes.len() {
            return Err(format!("{} bytes after the end of the mesh", bytes.len() - r.at));
        }
        let triangles = super::Triangles::of(triangles, nv);
        let faces = FaceBvh::from_order(&vertices, &triangles, order)
            .ok_or_else(|| "the BVH's triangle order is not a permutation of the triangles".to_string())?;
        let vertex_faces = crate::geometry::indices::Indices::of(vertex_faces, nf);
        let mesh = Mesh::assemble(vertices, triangles, vertex_normals, vertex_face_offsets, vertex_faces, mean_edge_length, faces);
        Ok((mesh, warnings))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::test_shapes::icosphere;
    use nalgebra::{Point3, Vector3};

    fn same(a: &Mesh, b: &Mesh) {
        assert_eq!(a.vertices, b.vertices);
        assert_eq!(a.triangles, b.triangles);
        assert_eq!(a.vertex_normals, b.vertex_normals);
        assert_eq!(a.vertex_face_offsets, b.vertex_face_offsets);
        assert_eq!(a.vertex_faces, b.vertex_faces);
        assert_eq!(a.face_neighbours(), b.face_neighbours());
        assert_eq!(a.mean_edge_length.to_bits(), b.mean_edge_length.to_bits());
        assert_eq!(a.aabb, b.aabb);
        assert_eq!(a.faces.order(), b.faces.order());
    }

    #[test]
    fn a_stored_mesh_reads_back_as_the_same_mesh_answering_the_same_queries() {
        let mesh = icosphere(20.0, 3);
        let warnings = vec!["merged 3 duplicate vertices (bit-equal positions) of 645".to_string(), "ünïcode".to_string()];
        let (back, w) = Mesh::from_stored(&mesh.to_stored(&warnings)).unwrap();
        same(&mesh, &back);
        assert_eq!(w, warnings);
        // The k-d tree is built on the first query that needs it, not on reading; the grid's
        // queries and the exact ones never need it.
        assert_eq!(back.memory().kd_tree, 0);
        let grid = back.prepare_near_grid().clone();
        assert!(back.memory().kd_tree > 0, "the grid is built from the k-d tree");
        let (again, _) = Mesh::from_stored(&mesh.to_stored(&warnings)).unwrap();
        again.install_near_grid(grid).unwrap();
        let p = Point3::new(20.5, 0.3, -0.2);
        assert_eq!(again.local_projection(&p), back.local_projection(&p));
        assert_eq!(again.project_point(&p), back.project_point(&p));
        assert_eq!(again.memory().kd_tree, 0, "a grid query or an exact one built the k-d tree");
        assert_eq!(again.vertices_within(&p, 9.0), mesh.vertices_within(&p, 9.0));
        assert!(again.memory().kd_tree > 0);
        for k in 0..50 {
            let t = k as f64 * 0.37;
            let p = Point3::new(25.0 * t.cos(), 18.0 * (1.3 * t).sin(), 21.0 * (0.7 * t).cos() - 3.0);
            assert_eq!(mesh.nearest_vertex_kd(&p), back.nearest_vertex_kd(&p));
            assert_eq!(mesh.vertices_within(&p, 9.0), back.vertices_within(&p, 9.0));
            let (a, b) = (mesh.project_point(&p), back.project_point(&p));
            assert_eq!((a.face, a.point, a.distance.to_bits()), (b.face, b.point, b.distance.to_bits()));
        }
        assert_eq!(mesh.memory().bvh, back.memory().bvh);
    }

    #[test]
    fn a_stored_mesh_builds_its_bvh_on_the_first_exact_query_and_the_same_tree() {
        let mesh = icosphere(20.0, 3);
        let order_bytes = mesh.faces.order().heap_bytes();
        let (back, _) = Mesh::from_stored(&mesh.to_stored(&[])).unwrap();
        assert_eq!(back.memory().bvh, order_bytes, "reading a mesh builds no BVH");
        back.prepare_near_grid();
        let near = Point3::new(20.4, 0.2, -0.1);
        assert_eq!(back.local_projection(&near), mesh.local_projection(&near));
        assert_eq!(back.memory().bvh, order_bytes, "a query in the grid's band needs no BVH");
        // The exact projection goes through the BVH, built then.
        let far = Point3::new(70.0, -4.0, 9.0);
        let (a, b) = (mesh.project_point(&far), back.project_point(&far));
        assert_eq!((a.face, a.point, a.distance.to_bits()), (b.face, b.point, b.distance.to_bits()));
        assert!(back.memory().bvh > order_bytes, "an exact query builds the BVH");
        assert_eq!(back.memory().bvh, mesh.memory().bvh, "the same tree as the mesh it was stored from");
        // A ray builds it too; both trees answer alike, vertices and edges (ties) included.
        let (fresh, _) = Mesh::from_stored(&mesh.to_stored(&[])).unwrap();
        let origin = Point3::new(0.0, 0.0, -100.0);
        assert_eq!(fresh.cast_ray(&origin, &Vector3::z()), mesh.cast_ray(&origin, &Vector3::z()));
        assert!(fresh.memory().bvh > order_bytes);
        for &v in &[0u32, 7, 50, 91] {
            let p = mesh.vertex(v) * 1.5;
            let (a, b) = (mesh.project_point(&p), fresh.project_point(&p));
            assert_eq!((a.face, a.point, a.distance.to_bits()), (b.face, b.point, b.distance.to_bits()));
        }
    }

    #[test]
    fn a_mesh_far_from_the_frames_origin_keeps_its_shape_and_reads_back_bit_for_bit() {
        let ball = icosphere(20.0, 3);
        let shift = Vector3::new(5e5, -3e5, 123.456);
        let far: Vec<Point3<f64>> = ball.vertices().iter().map(|p| p + shift).collect();
        let (mesh, warnings) = Mesh::from_triangles(far.clone(), ball.triangles().to_vec()).unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        assert_ne!(mesh.vertices().origin(), Vector3::zeros(), "an origin near the mesh");
        // Within 2⁻²⁴ of the mesh's 40 mm (its box's power of two is 64 mm).
        for (p, q) in mesh.vertices().iter().zip(&far) {
            assert!((p - q).norm() < 64.0 * 2f64.powi(-24) * 3f64.sqrt(), "{p} against {q}");
        }
        assert!((mesh.mean_edge_length() - ball.mean_edge_length()).abs() < 1e-5);
        let (back, _) = Mesh::from_stored(&mesh.to_stored(&[])).unwrap();
        same(&mesh, &back);
        let p = Point3::new(20.5, 0.3, -0.2) + shift;
        assert_eq!(back.project_point(&p), mesh.project_point(&p));
        assert!((mesh.project_point(&p).distance - ball.project_point(&(p - shift)).distance).abs() < 1e-5);
    }

    #[test]
    fn every_truncation_and_every_extra_byte_is_refused_with_its_reason() {
        let bytes = icosphere(5.0, 2).to_stored(&["one".to_string()]);
        for n in 0..bytes.len() {
            let e = Mesh::from_stored(&bytes[..n]).unwrap_err();
            assert!(e.contains("truncated") || e.contains("fit in the rest") || e.contains("offsets"), "{n}: {e}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(Mesh::from_stored(&longer).unwrap_err(), "1 bytes after the end of the mesh");
    }

    /// `bytes` with the u32 at `offset` overwritten.
    fn with_u32_at(bytes: &[u8], offset: usize, value: u32) -> Vec<u8> {
        let mut b = bytes.to_vec();
        b[offset..offset + 4].copy_from_slice(&value.to_le_bytes());
        b
    }

    #[test]
    fn a_well_formed_file_with_an_index_out_of_range_or_a_nan_is_refused_naming_the_part() {
        let mesh = icosphere(5.0, 2);
        let (nv, nf) = (mesh.n_vertices(), mesh.n_triangles());
        let bytes = mesh.to_stored(&[]);
        // warnings count, nv, nf, the origin, then the vertices' offsets.
        let triangles = 24 + 24 + 12 * nv;
        let e = Mesh::from_stored(&with_u32_at(&bytes, triangles + 4, nv as u32)).unwrap_err();
        assert_eq!(e, format!("the triangles: entry 1 is {nv}, at most {} allowed", nv - 1));
        let normals = triangles + 12 * nf;
        let mut nan = bytes.clone();
        nan[normals + 4..normals + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(Mesh::from_stored(&nan).unwrap_err(), "the vertex normals: number 1 is NaN, not finite");
        let mut far = bytes.clone();
        far[24 + 16..24 + 24].copy_from_slice(&f64::INFINITY.to_le_bytes());
        assert_eq!(Mesh::from_stored(&far).unwrap_err(), "the origin: number 2 is inf, not finite");
        let mut off = bytes.clone();
        off[48 + 12 * 3..48 + 12 * 3 + 4].copy_from_slice(&f32::NEG_INFINITY.to_le_bytes());
        assert_eq!(Mesh::from_stored(&off).unwrap_err(), "the vertices: number 9 is -inf, not finite");
        let face_offsets = normals + 12 * nv;
        let e = Mesh::from_stored(&with_u32_at(&bytes, face_offsets + 4, 3 * nf as u32 + 1)).unwrap_err();
        assert!(e.starts_with("the vertex-face offsets: offset 2"), "{e}");
        let vertex_faces = face_offsets + 4 * (nv + 1);
        let e = Mesh::from_stored(&with_u32_at(&bytes, vertex_faces, nf as u32)).unwrap_err();
        assert!(e.starts_with("the vertex faces: entry 0"), "{e}");
        let order = bytes.len() - 4 * nf;
        let e = Mesh::from_stored(&with_u32_at(&bytes, order, mesh.faces.order().at(1))).unwrap_err();
        assert_eq!(e, "the BVH's triangle order is not a permutation of the triangles");
        let huge = with_u32_at(&bytes, 8, u32::MAX);
        assert!(Mesh::from_stored(&huge).unwrap_err().starts_with("the vertex count at byte 8"));
    }
}
