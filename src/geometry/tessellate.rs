//! Tessellation of a closed-form surface over its `(u, v)` domain, for display and for tests of
//! the mesh pipeline against exact curvature.

use nalgebra::Point3;

use super::surface::{Domain, Surface, parametric_normal};

/// A triangle grid of `s(u, v)`: `nu × nv` vertices, faces wound so their normals point outward.
pub fn tessellate(surface: &dyn Surface, domain: &Domain, nu: usize, nv: usize) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let nu = nu.max(2);
    let nv = nv.max(2);
    // Periodic directions do not repeat their seam vertex.
    let cols = if domain.u_periodic { nu } else { nu + 1 };
    let rows = if domain.v_periodic { nv } else { nv + 1 };
    let (du, dv) = (domain.extent().0 / nu as f64, domain.extent().1 / nv as f64);
    let mut vertices = Vec::with_capacity(cols * rows);
    for j in 0..rows {
        for i in 0..cols {
            vertices.push(surface.point(domain.u.0 + i as f64 * du, domain.v.0 + j as f64 * dv));
        }
    }
    let idx = |i: usize, j: usize| ((j % rows) * cols + (i % cols)) as u32;
    // Orientation: compare s_u × s_v with the outward normal once, in the middle of the domain.
    let mid = surface.derivatives(domain.u.0 + 0.5 * domain.extent().0, domain.v.0 + 0.37 * domain.extent().1);
    let flip = parametric_normal(surface, &mid).is_some_and(|n| mid.su.cross(&mid.sv).dot(&n) < 0.0);
    let mut triangles = Vec::with_capacity(2 * nu * nv);
    for j in 0..nv {
        for i in 0..nu {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            if flip {
                triangles.push([a, c, b]);
                triangles.push([a, d, c]);
            } else {
                triangles.push([a, b, c]);
                triangles.push([a, c, d]);
            }
        }
    }
    // Poles of spheres and ellipsoids are outside the default domain, so no face degenerates there.
    (vertices, triangles)
}
