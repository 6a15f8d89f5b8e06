//! The bundled model database: deterministic generators for the everyday objects tactus ships
//! as triangle meshes (`assets/meshes/NAME.obj`), real size in millimetres, outward winding.
//!
//! Two constructions keep every surface smooth enough for curvature from local quadric fits
//! (method §VI), with no staircase artefacts:
//! - **swept profiles** (surfaces of revolution, fluted and bent sweeps) tessellated directly
//!   from their parametric form: rings spaced by arc length, each ring's vertices spaced by arc
//!   length, consecutive rings zipped together, poles closed by fans;
//! - **blended implicit primitives** (exponential smooth union of spheres, ellipsoids, round
//!   cones and tori, which is C∞ where the primitives are smooth) meshed with naive surface nets
//!   (`fast-surface-nets`) on a fine grid, evened out by Taubin smoothing, then projected back
//!   onto the zero level set by Newton steps, so every vertex lies on the smooth surface.
//!
//! Sizes follow the objects: a 30k-vertex budget per model (48k for the mug, whose thin wall
//! needs a finer grid; 36k for the teapot) sets the edge length, about 0.7–1.7 mm.
//!
//! Everything is a pure function of the code: no randomness, no hash-map iteration, and models
//! are generated on worker threads but each one entirely on one thread, so the output is the
//! same bit for bit on every run.

use std::f64::consts::{PI, TAU};
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use fast_surface_nets::ndshape::{RuntimeShape, Shape};
use fast_surface_nets::{SurfaceNetsBuffer, surface_nets};
use nalgebra::{Point3, Rotation3, Vector3};

/// One generated model: its name (the file stem) and its triangle soup.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratedMesh {
    /// File stem of the model, e.g. `"mug"`.
    pub name: &'static str,
    /// One-line description of the object and its size.
    pub description: &'static str,
    /// Vertex positions in the model frame, millimetres.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// Whether a bundled model is a closed surface or a thin shell with open boundaries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SurfaceKind {
    /// Watertight: every edge is shared by exactly two triangles, the signed volume is positive.
    Closed,
    /// Open thin shell: boundary edges belong to one triangle; normals face the object's outside.
    OpenShell,
}

/// What one bundled model is: its name, description, surface kind and generator.
struct ModelSpec {
    name: &'static str,
    description: &'static str,
    kind: SurfaceKind,
    /// Builds the model with its vertex budget multiplied by the argument.
    build: fn(f64) -> Soup,
}

const MODELS: [ModelSpec; 12] = [
    ModelSpec {
        name: "mug",
        description: "ceramic coffee mug with a ring handle and a rolled lip, 82 mm body diameter, 96 mm tall, 5 mm wall",
        kind: SurfaceKind::Closed,
        build: mug,
    },
    ModelSpec {
        name: "bowl",
        description: "cereal bowl with a foot ring and a rounded rim, 162 mm diameter, 63 mm tall, 4 mm wall",
        kind: SurfaceKind::Closed,
        build: bowl,
    },
    ModelSpec {
        name: "teapot",
        description: "melon-ribbed round teapot with lid, knob, curved spout and ring handle, 206 mm long, 106 mm tall",
        kind: SurfaceKind::Closed,
        build: teapot,
    },
    ModelSpec {
        name: "vase",
        description: "bulbous fluted flower vase as an open thin shell (open mouth), 102 mm wide, 182 mm tall",
        kind: SurfaceKind::OpenShell,
        build: vase,
    },
    ModelSpec {
        name: "funnel",
        description: "kitchen funnel as an open thin shell (open at both ends), 132 mm wide, 96 mm tall",
        kind: SurfaceKind::OpenShell,
        build: funnel,
    },
    ModelSpec {
        name: "screwdriver",
        description: "flat-blade screwdriver with a six-flute grip, 195 mm long, 32 mm grip diameter",
        kind: SurfaceKind::Closed,
        build: screwdriver,
    },
    ModelSpec {
        name: "hammer",
        description: "claw hammer with an oval handle, round striking face and curved claw, 316 mm tall, 134 mm head",
        kind: SurfaceKind::Closed,
        build: hammer,
    },
    ModelSpec {
        name: "apple",
        description: "apple with stem and calyx dimples and five lobes, 76 mm diameter, 65 mm tall",
        kind: SurfaceKind::Closed,
        build: apple,
    },
    ModelSpec {
        name: "banana",
        description: "curved banana with a rounded-pentagon cross-section and a stem neck, 186 mm along the spine",
        kind: SurfaceKind::Closed,
        build: banana,
    },
    ModelSpec {
        name: "rubber_duck",
        description: "rubber duck toy with head, beak, eyes, wings and tail, 124 mm long, 91 mm tall",
        kind: SurfaceKind::Closed,
        build: rubber_duck,
    },
    ModelSpec {
        name: "teddy_bear",
        description: "sitting teddy bear toy with ears, muzzle, eyes, arms and legs, 117 mm tall",
        kind: SurfaceKind::Closed,
        build: teddy_bear,
    },
    ModelSpec {
        name: "toy_turtle",
        description: "toy turtle with a domed scuted shell, head, four flippers and tail, 151 mm long",
        kind: SurfaceKind::Closed,
        build: toy_turtle,
    },
];

/// Names of every bundled model, in the order `bundled_models` returns them.
pub fn bundled_model_names() -> Vec<&'static str> {
    MODELS.iter().map(|spec| spec.name).collect()
}

/// Whether the bundled model `name` is closed or an open shell; `None` for an unknown name.
pub fn bundled_model_kind(name: &str) -> Option<SurfaceKind> {
    MODELS.iter().find(|spec| spec.name == name).map(|spec| spec.kind)
}

/// Generates the one bundled model called `name`; `None` for an unknown name.
pub fn generate_model(name: &str) -> Option<GeneratedMesh> {
    generate_model_scaled(name, 1.0)
}

/// Generates the bundled model `name` with its vertex budget multiplied by `budget_scale`
/// (1.0 gives the bundled mesh; smaller values give quick previews); `None` for an unknown name.
pub fn generate_model_scaled(name: &str, budget_scale: f64) -> Option<GeneratedMesh> {
    MODELS.iter().find(|spec| spec.name == name).map(|spec| generate_spec(spec, budget_scale))
}

fn generate_spec(spec: &ModelSpec, budget_scale: f64) -> GeneratedMesh {
    let soup = (spec.build)(budget_scale);
    GeneratedMesh { name: spec.name, description: spec.description, vertices: soup.vertices, triangles: soup.triangles }
}

/// Every bundled model, deterministic bit for bit (no randomness, or a fixed seed; no HashMap iteration order effects).
///
/// Models are built in parallel on up to `available_parallelism` threads; each model is built
/// on a single thread and results are returned in the fixed order of `bundled_model_names`.
pub fn bundled_models() -> Vec<GeneratedMesh> {
    bundled_models_scaled(1.0)
}

/// Every bundled model with its vertex budget multiplied by `budget_scale` (see
/// `generate_model_scaled`), built in parallel, in the order of `bundled_model_names`.
pub fn bundled_models_scaled(budget_scale: f64) -> Vec<GeneratedMesh> {
    let n_workers = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).clamp(1, MODELS.len());
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<GeneratedMesh>>> = Mutex::new(vec![None; MODELS.len()]);
    std::thread::scope(|scope| {
        for _ in 0..n_workers {
            scope.spawn(|| {
                loop {
                    let model_idx = next.fetch_add(1, Ordering::SeqCst);
                    let Some(spec) = MODELS.get(model_idx) else {
                        break;
                    };
                    let mesh = generate_spec(spec, budget_scale);
                    if let Ok(mut slots) = results.lock() {
                        slots[model_idx] = Some(mesh);
                    }
                }
            });
        }
    });
    // A worker can only fail to fill its slot by panicking, and `scope` re-raises that panic.
    results.into_inner().unwrap_or_else(|poisoned| poisoned.into_inner()).into_iter().flatten().collect()
}

impl GeneratedMesh {
    /// The OBJ text of this mesh: a header comment, `v x y z` lines with six decimals (mm),
    /// then `f a b c` lines with 1-based indices.
    pub fn to_obj_string(&self) -> String {
        use std::fmt::Write as _;
        let mut text = String::with_capacity(self.vertices.len() * 36 + self.triangles.len() * 24);
        // Writing into a String cannot fail.
        let _ = writeln!(text, "# tactus bundled model {}: {}; regenerate with `tactus assets generate`", self.name, self.description);
        let _ = writeln!(
            text,
            "# {} vertices, {} triangles, millimetres, counter-clockwise seen from outside",
            self.vertices.len(),
            self.triangles.len()
        );
        // Values that print as zero are written as 0.000000, never -0.000000.
        let tidy = |c: f64| if c.abs() < 5e-7 { 0.0 } else { c };
        for p in &self.vertices {
            let _ = writeln!(text, "v {:.6} {:.6} {:.6}", tidy(p.x), tidy(p.y), tidy(p.z));
        }
        for t in &self.triangles {
            let _ = writeln!(text, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        text
    }
}

/// Writes one mesh as OBJ text ("v x y z" with a fixed format such as {:.6}, "f a b c" 1-based) to `path` atomically (write a temp file in the same folder, then rename).
///
/// The folder is created when missing (`crate::io::write_atomic`).
pub fn write_obj(mesh: &GeneratedMesh, path: &Path) -> std::io::Result<()> {
    crate::io::write_atomic(path, mesh.to_obj_string().as_bytes())
}

// ---------------------------------------------------------------------------------------------
// Triangle soups
// ---------------------------------------------------------------------------------------------

/// A mesh under construction.
#[derive(Clone, Debug, Default)]
struct Soup {
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
}

impl Soup {
    /// Signed volume `Σ det(a, b, c) / 6`, positive for a closed mesh with outward winding.
    fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    fn flip(&mut self) {
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
    }

    /// Flips a closed mesh whose winding is inward.
    fn orient_outward(mut self) -> Self {
        if self.signed_volume() < 0.0 {
            self.flip();
        }
        self
    }

    /// Sorted, deduplicated vertex neighbours (deterministic order).
    fn neighbours(&self) -> Vec<Vec<u32>> {
        let mut nbrs = vec![Vec::new(); self.vertices.len()];
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                nbrs[a as usize].push(b);
                nbrs[b as usize].push(a);
            }
        }
        for list in &mut nbrs {
            list.sort_unstable();
            list.dedup();
        }
        nbrs
    }

    /// Drops vertices no triangle uses, keeping the order of the others.
    fn compact(mut self) -> Self {
        let mut used = vec![false; self.vertices.len()];
        for t in &self.triangles {
            for &i in t {
                used[i as usize] = true;
            }
        }
        let mut remap = vec![u32::MAX; self.vertices.len()];
        let mut kept = Vec::with_capacity(self.vertices.len());
        for (i, p) in self.vertices.iter().enumerate() {
            if used[i] {
                remap[i] = kept.len() as u32;
                kept.push(*p);
            }
        }
        for t in &mut self.triangles {
            *t = t.map(|i| remap[i as usize]);
        }
        self.vertices = kept;
        self
    }
}

// ---------------------------------------------------------------------------------------------
// Parametric tessellation of swept profiles
// ---------------------------------------------------------------------------------------------

/// How a swept surface ends at `t = 0` or `t = 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum End {
    /// The whole ring collapses to one point on the axis; closed by a triangle fan.
    Pole,
    /// The ring is an open boundary of the surface.
    Open,
}

/// Number of parameter steps used to measure meridian arc length.
const MERIDIAN_STEPS: usize = 2048;
/// Angles at which meridians are measured (the longest one sets the ring spacing).
const MERIDIAN_ANGLES: usize = 16;
/// Samples per ring used to measure its perimeter and space its vertices.
const RING_SAMPLES: usize = 512;
/// Area of the surface per vertex of an equilateral mesh with edge `e` is `√3/2 e²`.
const AREA_PER_VERTEX_FACTOR: f64 = 0.866_025_403_784_438_6;

/// Numerical area of `surface(t, φ)` over `[0,1] × [0, 2π)`.
fn surface_area(surface: &dyn Fn(f64, f64) -> Point3<f64>) -> f64 {
    let (nt, nphi) = (240, 180);
    let mut area = 0.0;
    for i in 0..nt {
        let (t0, t1) = (i as f64 / nt as f64, (i + 1) as f64 / nt as f64);
        for j in 0..nphi {
            let (f0, f1) = (TAU * j as f64 / nphi as f64, TAU * (j + 1) as f64 / nphi as f64);
            let p00 = surface(t0, f0);
            let p10 = surface(t1, f0);
            let p01 = surface(t0, f1);
            let p11 = surface(t1, f1);
            area += 0.5 * (p10 - p00).cross(&(p01 - p00)).norm();
            area += 0.5 * (p10 - p11).cross(&(p01 - p11)).norm();
        }
    }
    area
}

/// Tessellates `surface(t, φ)` (t in [0, 1] along the profile, φ in [0, 2π) around it, periodic)
/// with about `target_vertices` vertices of near-equilateral triangles.
///
/// Winding: triangles go `(φ, φ+dφ, t+dt)`, so the face normal is `∂S/∂φ × ∂S/∂t`; callers pick
/// the parametrisation direction so that this points to the outside.
fn tessellate_sweep(surface: &dyn Fn(f64, f64) -> Point3<f64>, start: End, end: End, target_vertices: usize) -> Soup {
    let area = surface_area(surface);
    let edge = (area / (AREA_PER_VERTEX_FACTOR * target_vertices as f64)).sqrt();

    // Longest meridian arc length as a function of t.
    let mut cum = vec![0.0; MERIDIAN_STEPS + 1];
    let angles: Vec<f64> = (0..MERIDIAN_ANGLES).map(|j| TAU * (j as f64 + 0.5) / MERIDIAN_ANGLES as f64).collect();
    let mut prev: Vec<Point3<f64>> = angles.iter().map(|&phi| surface(0.0, phi)).collect();
    for k in 0..MERIDIAN_STEPS {
        let t1 = (k + 1) as f64 / MERIDIAN_STEPS as f64;
        let mut ds_max: f64 = 0.0;
        for (j, &phi) in angles.iter().enumerate() {
            let p = surface(t1, phi);
            ds_max = ds_max.max((p - prev[j]).norm());
            prev[j] = p;
        }
        cum[k + 1] = cum[k] + ds_max;
    }
    let length = cum[MERIDIAN_STEPS];
    let n_rows = ((length / (edge * AREA_PER_VERTEX_FACTOR)).round() as usize).max(2);
    let t_of_row = |row: usize| -> f64 {
        if row == 0 {
            return 0.0;
        }
        if row == n_rows {
            return 1.0;
        }
        let target = length * row as f64 / n_rows as f64;
        let k = cum.partition_point(|&c| c <= target).clamp(1, MERIDIAN_STEPS) - 1;
        let span = cum[k + 1] - cum[k];
        let frac = if span > 0.0 { (target - cum[k]) / span } else { 0.0 };
        (k as f64 + frac) / MERIDIAN_STEPS as f64
    };

    let mut soup = Soup::default();
    // Each row: (vertex index, φ) in increasing φ; a pole row has a single entry.
    let mut rows: Vec<Vec<(u32, f64)>> = Vec::with_capacity(n_rows + 1);
    for row in 0..=n_rows {
        let t = t_of_row(row);
        let is_pole = (row == 0 && start == End::Pole) || (row == n_rows && end == End::Pole);
        if is_pole {
            rows.push(vec![(soup.vertices.len() as u32, 0.0)]);
            soup.vertices.push(surface(t, 0.0));
            continue;
        }
        let samples: Vec<Point3<f64>> = (0..=RING_SAMPLES).map(|j| surface(t, TAU * j as f64 / RING_SAMPLES as f64)).collect();
        let mut ring_cum = vec![0.0; RING_SAMPLES + 1];
        for j in 0..RING_SAMPLES {
            ring_cum[j + 1] = ring_cum[j] + (samples[j + 1] - samples[j]).norm();
        }
        let perimeter = ring_cum[RING_SAMPLES];
        let n_ring = ((perimeter / edge).round() as usize).max(3);
        let offset = if row % 2 == 1 { 0.5 } else { 0.0 };
        let mut ring = Vec::with_capacity(n_ring);
        for j in 0..n_ring {
            let target = perimeter * (j as f64 + offset) / n_ring as f64;
            let k = ring_cum.partition_point(|&c| c <= target).clamp(1, RING_SAMPLES) - 1;
            let span = ring_cum[k + 1] - ring_cum[k];
            let frac = if span > 0.0 { (target - ring_cum[k]) / span } else { 0.0 };
            let phi = TAU * (k as f64 + frac) / RING_SAMPLES as f64;
            ring.push((soup.vertices.len() as u32, phi));
            soup.vertices.push(surface(t, phi));
        }
        rows.push(ring);
    }
    for pair in rows.windows(2) {
        zip_rings(&pair[0], &pair[1], &mut soup.triangles);
    }
    soup
}

/// Triangulates the band between ring `a` (at t) and ring `b` (at t + dt), either of which may
/// be a single pole vertex, advancing greedily along whichever ring's next vertex comes first.
fn zip_rings(a: &[(u32, f64)], b: &[(u32, f64)], tris: &mut Vec<[u32; 3]>) {
    match (a.len(), b.len()) {
        (1, _) => {
            let pole = a[0].0;
            for k in 0..b.len() {
                tris.push([pole, b[(k + 1) % b.len()].0, b[k].0]);
            }
        }
        (_, 1) => {
            let pole = b[0].0;
            for k in 0..a.len() {
                tris.push([a[k].0, a[(k + 1) % a.len()].0, pole]);
            }
        }
        (na, nb) => {
            let a0 = a[0].1;
            let wrapped = |d: f64| (d + PI).rem_euclid(TAU) - PI;
            let mut j0 = 0;
            for j in 1..nb {
                if wrapped(b[j].1 - a0).abs() < wrapped(b[j0].1 - a0).abs() {
                    j0 = j;
                }
            }
            let shift = ((a0 - b[j0].1) / TAU).round() * TAU;
            let a_seq = |k: usize| (a[k % na].0, a[k % na].1 + TAU * (k / na) as f64);
            let b_seq = |k: usize| {
                let j = j0 + k;
                (b[j % nb].0, b[j % nb].1 + TAU * (j / nb) as f64 + shift)
            };
            let (mut ia, mut ib) = (0, 0);
            while ia < na || ib < nb {
                let advance_a = ib == nb || (ia < na && a_seq(ia + 1).1 <= b_seq(ib + 1).1);
                if advance_a {
                    tris.push([a_seq(ia).0, a_seq(ia + 1).0, b_seq(ib).0]);
                    ia += 1;
                } else {
                    tris.push([a_seq(ia).0, b_seq(ib + 1).0, b_seq(ib).0]);
                    ib += 1;
                }
            }
        }
    }
}

/// A clamped uniform cubic B-spline in the plane: C2, interpolates its first and last control
/// points with tangents along the first and last control-polygon legs.
struct CubicBSpline {
    ctrl: Vec<[f64; 2]>,
    knots: Vec<f64>,
}

impl CubicBSpline {
    fn new(ctrl: &[[f64; 2]]) -> Self {
        let n = ctrl.len().max(4);
        let mut ctrl = ctrl.to_vec();
        while ctrl.len() < 4 {
            ctrl.push(*ctrl.last().unwrap_or(&[0.0, 0.0]));
        }
        let spans = n - 3;
        let mut knots = vec![0.0; 4];
        knots.extend((1..spans).map(|i| i as f64));
        knots.extend([spans as f64; 4]);
        Self { ctrl, knots }
    }

    /// Point at `t` in [0, 1] (de Boor's algorithm).
    fn eval(&self, t: f64) -> [f64; 2] {
        let n = self.ctrl.len();
        let u = t.clamp(0.0, 1.0) * (n - 3) as f64;
        let k = (u.floor() as usize).min(n - 4) + 3;
        let mut d = [self.ctrl[k - 3], self.ctrl[k - 2], self.ctrl[k - 1], self.ctrl[k]];
        for r in 1..=3 {
            for j in (r..=3).rev() {
                let i = j + k - 3;
                let alpha = (u - self.knots[i]) / (self.knots[i + 4 - r] - self.knots[i]);
                d[j] = [(1.0 - alpha) * d[j - 1][0] + alpha * d[j][0], (1.0 - alpha) * d[j - 1][1] + alpha * d[j][1]];
            }
        }
        d[3]
    }
}

/// A G1 planar curve made of straight lines and circular arcs (turtle construction), evaluated
/// by arc length: the natural description of turned pottery profiles.
struct ArcProfile {
    segments: Vec<ArcSegment>,
    x: f64,
    y: f64,
    heading: f64,
    length: f64,
}

#[derive(Clone, Copy)]
struct ArcSegment {
    x0: f64,
    y0: f64,
    heading0: f64,
    /// Signed curvature, positive for a left (counter-clockwise) turn; zero for a line.
    kappa: f64,
    s0: f64,
    len: f64,
}

impl ArcSegment {
    fn at(&self, sigma: f64) -> [f64; 2] {
        let h = self.heading0;
        if self.kappa.abs() < 1e-12 {
            [self.x0 + sigma * h.cos(), self.y0 + sigma * h.sin()]
        } else {
            let h1 = h + self.kappa * sigma;
            [self.x0 + (h1.sin() - h.sin()) / self.kappa, self.y0 + (h.cos() - h1.cos()) / self.kappa]
        }
    }
}

impl ArcProfile {
    fn start(x: f64, y: f64, heading_deg: f64) -> Self {
        Self { segments: Vec::new(), x, y, heading: heading_deg.to_radians(), length: 0.0 }
    }

    fn push(&mut self, kappa: f64, len: f64) -> &mut Self {
        let seg = ArcSegment { x0: self.x, y0: self.y, heading0: self.heading, kappa, s0: self.length, len };
        [self.x, self.y] = seg.at(len);
        self.heading += kappa * len;
        self.length += len;
        self.segments.push(seg);
        self
    }

    fn line(&mut self, len: f64) -> &mut Self {
        self.push(0.0, len)
    }

    /// Circular arc of `radius` turning by `turn_deg` (positive: left).
    fn arc(&mut self, radius: f64, turn_deg: f64) -> &mut Self {
        let turn = turn_deg.to_radians();
        self.push(turn.signum() / radius, turn.abs() * radius)
    }

    /// Straight line along the current heading (which must point at the axis) until x = 0.
    fn line_to_axis(&mut self) -> &mut Self {
        let len = self.x / -self.heading.cos();
        self.line(len)
    }

    /// Point at `t` in [0, 1] of the arc length.
    fn eval(&self, t: f64) -> [f64; 2] {
        let s = t.clamp(0.0, 1.0) * self.length;
        let idx = self.segments.partition_point(|seg| seg.s0 <= s).max(1) - 1;
        let seg = &self.segments[idx];
        seg.at((s - seg.s0).min(seg.len))
    }
}

/// Point on the surface of revolution about z of the profile point `(r, z)` at angle `phi`.
fn revolve([r, z]: [f64; 2], phi: f64) -> Point3<f64> {
    Point3::new(r * phi.cos(), r * phi.sin(), z)
}

/// C2 smooth step from 0 at `x <= 0` to 1 at `x >= 1` (smootherstep).
fn smootherstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (x * (6.0 * x - 15.0) + 10.0)
}

/// Rule for the implicit models: every feature radius (tube, tip, crest) is at least about
/// four grid cells, and parts meet at steep angles. Thinner features or surfaces running close
/// and parallel make ambiguous grid faces, where surface nets produces non-manifold edges.
///
/// Default vertex budget of one model (the brief: 25k–35k keeps the repository small).
const TARGET_VERTICES: usize = 30_000;
/// The mug's budget: its 5 mm wall and rim need a finer grid than the other models.
const MUG_TARGET_VERTICES: usize = 48_000;

/// The teapot's budget: the largest implicit model, it needs more vertices to keep its spout
/// tip and handle at least four grid cells in radius.
const TEAPOT_TARGET_VERTICES: usize = 36_000;

fn budgeted(target: usize, scale: f64) -> usize {
    ((target as f64 * scale).round() as usize).max(500)
}

fn bowl(budget: f64) -> Soup {
    // Profile from the underside centre, out along the recessed underside, over the foot ring,
    // up the outer wall, round the rim, down the inner wall, to the inner bottom centre.
    let mut p = ArcProfile::start(0.0, 5.5, 0.0);
    p.line(30.0)
        .arc(2.5, -90.0)
        .arc(3.0, 180.0)
        .arc(4.0, -70.0)
        .arc(60.0, 60.0)
        .line(8.0)
        .arc(2.0, 180.0)
        .line(8.0)
        .arc(56.0, -60.0)
        .arc(20.0, -20.0)
        .line_to_axis();
    let surface = |t: f64, phi: f64| revolve(p.eval(t), phi);
    tessellate_sweep(&surface, End::Pole, End::Pole, budgeted(TARGET_VERTICES, budget)).orient_outward()
}

fn vase(budget: f64) -> Soup {
    let profile = CubicBSpline::new(&[
        [0.0, 0.0],
        [18.0, 0.0],
        [34.0, 0.0],
        [40.0, 1.5],
        [44.0, 9.0],
        [50.0, 38.0],
        [52.0, 64.0],
        [46.0, 100.0],
        [32.0, 128.0],
        [24.0, 148.0],
        [23.5, 164.0],
        [28.0, 175.0],
        [35.0, 182.0],
    ]);
    // Profile runs upward with the inside on its left, so ∂φ × ∂t faces the outside.
    let surface = |t: f64, phi: f64| {
        let [r, z] = profile.eval(t);
        // Eight broad flutes on the belly, faded in above the foot and out below the neck.
        let window = if (10.0..=140.0).contains(&z) { (PI * (z - 10.0) / 130.0).sin().powi(3) } else { 0.0 };
        revolve([r + 1.6 * window * (8.0 * phi).cos(), z], phi)
    };
    tessellate_sweep(&surface, End::Pole, End::Open, budgeted(TARGET_VERTICES, budget))
}

fn funnel(budget: f64) -> Soup {
    let profile = CubicBSpline::new(&[
        [4.2, 0.0],
        [4.6, 12.0],
        [5.2, 26.0],
        [5.8, 36.0],
        [8.0, 43.0],
        [18.0, 52.0],
        [38.0, 70.0],
        [57.0, 87.0],
        [62.0, 92.5],
        [66.0, 96.0],
    ]);
    let surface = |t: f64, phi: f64| revolve(profile.eval(t), phi);
    tessellate_sweep(&surface, End::Open, End::Open, budgeted(TARGET_VERTICES, budget))
}

fn screwdriver(budget: f64) -> Soup {
    let profile = CubicBSpline::new(&[
        [0.0, 0.0],
        [7.0, 0.0],
        [13.0, 1.5],
        [15.5, 6.0],
        [16.0, 14.0],
        [16.0, 30.0],
        [16.0, 50.0],
        [16.0, 70.0],
        [15.6, 84.0],
        [13.0, 92.0],
        [8.0, 99.0],
        [6.5, 104.0],
        [6.0, 110.0],
        [4.0, 113.0],
        [3.0, 116.0],
        [3.0, 140.0],
        [3.0, 165.0],
        [3.0, 184.0],
        [3.0, 189.0],
        [2.6, 192.5],
        [1.5, 194.5],
        [0.0, 194.5],
    ]);
    let surface = |t: f64, phi: f64| {
        let [r, z] = profile.eval(t);
        // Six rounded flutes on the grip, faded in and out with a C3 window along the axis.
        let window = if (12.0..=88.0).contains(&z) { (PI * (z - 12.0) / 76.0).sin().powi(4) } else { 0.0 };
        let groove = (0.5 + 0.5 * (6.0 * phi).cos()).powi(2);
        let r = r - 1.3 * window * groove;
        // Flat blade: the last 19 mm are widened along x and thinned along y.
        let blade = smootherstep((z - 175.0) / 15.0);
        let (sx, sy) = (1.0 + 0.3 * blade, 1.0 - 0.4 * blade);
        Point3::new(sx * r * phi.cos(), sy * r * phi.sin(), z)
    };
    tessellate_sweep(&surface, End::Pole, End::Pole, budgeted(TARGET_VERTICES, budget)).orient_outward()
}

fn apple(budget: f64) -> Soup {
    let radius = 38.0;
    let surface = |t: f64, phi: f64| {
        // Polar angle from the top (stem) pole; every term is even about both poles, and the
        // lobes vanish like sin⁵θ so that cos(5φ)·sin⁵θ is a polynomial there (smooth poles).
        let theta = PI * (1.0 - t);
        let stem_dimple = 0.3 * (-(theta / 0.36).powi(2)).exp();
        let calyx_dimple = 0.14 * (-((PI - theta) / 0.4).powi(2)).exp();
        let lobes = 0.06 * (5.0 * phi).cos() * theta.sin().powi(5) * 0.5 * (1.0 - theta.cos());
        let rho = radius * (1.0 + 0.08 * theta.cos() - stem_dimple - calyx_dimple) * (1.0 + lobes);
        Point3::new(rho * theta.sin() * phi.cos(), rho * theta.sin() * phi.sin(), rho * theta.cos() + 36.0)
    };
    tessellate_sweep(&surface, End::Pole, End::Pole, budgeted(TARGET_VERTICES, budget)).orient_outward()
}

fn banana(budget: f64) -> Soup {
    // Radius profile (ρ, s) along the spine: blunt blossom end at s = 0, stem neck at the end.
    let profile = CubicBSpline::new(&[
        [0.0, 0.0],
        [5.0, 0.0],
        [10.0, 2.5],
        [15.0, 12.0],
        [17.5, 35.0],
        [18.0, 90.0],
        [17.0, 128.0],
        [12.0, 148.0],
        [6.5, 160.0],
        [5.5, 172.0],
        [5.5, 181.0],
        [4.0, 186.0],
        [0.0, 186.0],
    ]);
    let (rho_max, spine_radius, half_length) = (18.0, 150.0, 93.0);
    let surface = |t: f64, phi: f64| {
        let [rho, s] = profile.eval(t);
        let beta = (s - half_length) / spine_radius;
        let centre = Vector3::new(spine_radius * beta.sin(), 0.0, spine_radius * (1.0 - beta.cos()) + rho_max);
        let normal = Vector3::new(-beta.sin(), 0.0, beta.cos());
        let binormal = Vector3::y();
        // Rounded pentagon; the corners fade like ρ⁴ so the ends stay round and smooth.
        let pentagon = 1.0 + 0.045 * (rho / rho_max).powi(4) * (5.0 * phi).cos();
        Point3::from(centre + rho * pentagon * (phi.cos() * normal + phi.sin() * binormal))
    };
    tessellate_sweep(&surface, End::Pole, End::Pole, budgeted(TARGET_VERTICES, budget)).orient_outward()
}

// ---------------------------------------------------------------------------------------------
// Blended implicit primitives
// ---------------------------------------------------------------------------------------------

/// Exponential smooth minimum (smooth union) of distances with blend length `k` mm: C∞,
/// `min(d) - k ln Σ exp(-(d_i - min)/k)`.
fn smooth_union(ds: &[f64], k: f64) -> f64 {
    let m = ds.iter().copied().fold(f64::INFINITY, f64::min);
    let sum: f64 = ds.iter().map(|d| (-(d - m) / k).exp()).sum();
    m - k * sum.ln()
}

/// Exponential smooth maximum (smooth intersection; subtraction is `smooth_max(a, -b)`).
fn smooth_max(a: f64, b: f64, k: f64) -> f64 {
    -smooth_union(&[-a, -b], k)
}

fn p3(x: f64, y: f64, z: f64) -> Point3<f64> {
    Point3::new(x, y, z)
}

#[derive(Clone, Copy)]
struct Ellipsoid {
    centre: Point3<f64>,
    /// Model-from-local rotation.
    rotation: Rotation3<f64>,
    radii: Vector3<f64>,
}

impl Ellipsoid {
    fn new(centre: Point3<f64>, radii: [f64; 3], roll_pitch_yaw_deg: [f64; 3]) -> Self {
        let [r, p, y] = roll_pitch_yaw_deg.map(f64::to_radians);
        Self { centre, rotation: Rotation3::from_euler_angles(r, p, y), radii: Vector3::from(radii) }
    }

    /// Approximate signed distance `k0 (k0 - 1) / k1` (exact on the surface's zero set).
    fn sd(&self, p: &Point3<f64>) -> f64 {
        let q = self.rotation.inverse_transform_vector(&(p - self.centre));
        let k0 = q.component_div(&self.radii).norm();
        let k1 = q.component_div(&self.radii.component_mul(&self.radii)).norm();
        if k1 < 1e-12 { -self.radii.min() } else { k0 * (k0 - 1.0) / k1 }
    }

    /// Point of the surface along the local unit direction `dir` (before rotation).
    fn surface_point(&self, dir: Vector3<f64>) -> Point3<f64> {
        let q = dir.component_mul(&self.radii);
        let scale = 1.0 / dir.component_mul(&dir).component_div(&q.component_mul(&q)).sum().sqrt().max(1e-12);
        let local = dir * scale;
        self.centre + self.rotation * local
    }
}

/// Capsule with linearly varying radius from `a` (radius `r1`) to `b` (radius `r2`), exact SDF.
#[derive(Clone, Copy)]
struct RoundCone {
    a: Point3<f64>,
    b: Point3<f64>,
    r1: f64,
    r2: f64,
}

impl RoundCone {
    fn new(a: Point3<f64>, r1: f64, b: Point3<f64>, r2: f64) -> Self {
        Self { a, b, r1, r2 }
    }

    fn sd(&self, p: &Point3<f64>) -> f64 {
        let ba = self.b - self.a;
        let l2 = ba.dot(&ba);
        let rr = self.r1 - self.r2;
        let a2 = l2 - rr * rr;
        let il2 = 1.0 / l2;
        let pa = p - self.a;
        let y = pa.dot(&ba);
        let z = y - l2;
        let x2 = (pa * l2 - ba * y).norm_squared();
        let y2 = y * y * l2;
        let z2 = z * z * l2;
        let k = rr.signum() * rr * rr * x2;
        if z.signum() * a2 * z2 > k {
            return (x2 + z2).sqrt() * il2 - self.r2;
        }
        if y.signum() * a2 * y2 < k {
            return (x2 + y2).sqrt() * il2 - self.r1;
        }
        ((x2 * a2 * il2).sqrt() + y * rr) * il2 - self.r1
    }
}

/// Tube around a cubic Bézier centre curve with a smoothly varying radius: the field is the
/// distance to the closest curve point minus the radius there, smooth away from the curve's
/// medial axis. The radius B-spline is flat at both ends, so the spherical end caps meet the
/// tube with a continuous tangent plane.
struct Tube {
    ctrl: [Vector3<f64>; 4],
    radius: CubicBSpline,
    polyline: Vec<Point3<f64>>,
}

/// Segments of the polyline that seeds the closest-point search on a tube's centre curve.
const TUBE_SEGMENTS: usize = 16;

impl Tube {
    /// `radii` are B-spline control values spread uniformly over the curve parameter; the first
    /// and last are repeated so that the radius is flat at the ends.
    fn new(ctrl: [Point3<f64>; 4], radii: &[f64]) -> Self {
        let mut values = vec![[0.0, radii[0]]];
        values.extend(radii.iter().map(|&r| [0.0, r]));
        values.push([0.0, radii[radii.len() - 1]]);
        let ctrl = ctrl.map(|p| p.coords);
        let mut tube = Self { ctrl, radius: CubicBSpline::new(&values), polyline: Vec::new() };
        tube.polyline = (0..=TUBE_SEGMENTS).map(|i| tube.point(i as f64 / TUBE_SEGMENTS as f64)).collect();
        tube
    }

    fn point(&self, t: f64) -> Point3<f64> {
        let [a, b, c, d] = self.ctrl;
        let s = 1.0 - t;
        Point3::from(a * (s * s * s) + b * (3.0 * s * s * t) + c * (3.0 * s * t * t) + d * (t * t * t))
    }

    fn d1(&self, t: f64) -> Vector3<f64> {
        let [a, b, c, d] = self.ctrl;
        let s = 1.0 - t;
        (b - a) * (3.0 * s * s) + (c - b) * (6.0 * s * t) + (d - c) * (3.0 * t * t)
    }

    fn d2(&self, t: f64) -> Vector3<f64> {
        let [a, b, c, d] = self.ctrl;
        (c - b * 2.0 + a) * (6.0 * (1.0 - t)) + (d - c * 2.0 + b) * (6.0 * t)
    }

    fn sd(&self, p: &Point3<f64>) -> f64 {
        let mut best = (f64::INFINITY, 0.0);
        for (i, seg) in self.polyline.windows(2).enumerate() {
            let ab = seg[1] - seg[0];
            let u = ((p - seg[0]).dot(&ab) / ab.norm_squared().max(1e-18)).clamp(0.0, 1.0);
            let d2 = (p - (seg[0] + ab * u)).norm_squared();
            if d2 < best.0 {
                best = (d2, (i as f64 + u) / TUBE_SEGMENTS as f64);
            }
        }
        let mut t = best.1;
        for _ in 0..3 {
            let c = self.point(t) - p;
            let d1 = self.d1(t);
            let h = d1.norm_squared() + c.dot(&self.d2(t));
            if h > 1e-12 {
                t = (t - c.dot(&d1) / h).clamp(0.0, 1.0);
            }
        }
        (self.point(t) - p).norm() - self.radius.eval(t)[1]
    }
}

/// Torus whose centre circle lies in the plane y = `centre.y`, parallel to xz, with an elliptic
/// tube (half-width `tube_in_plane` in the xz plane, `tube_y` along y).
#[derive(Clone, Copy)]
struct TorusY {
    centre: Point3<f64>,
    major: f64,
    tube_in_plane: f64,
    tube_y: f64,
}

impl TorusY {
    fn sd(&self, p: &Point3<f64>) -> f64 {
        let d = p - self.centre;
        let qx = (d.x * d.x + d.z * d.z).sqrt() - self.major;
        let qy = d.y;
        let (a, b) = (self.tube_in_plane, self.tube_y);
        let k0 = ((qx / a).powi(2) + (qy / b).powi(2)).sqrt();
        let k1 = ((qx / (a * a)).powi(2) + (qy / (b * b)).powi(2)).sqrt();
        if k1 < 1e-12 { -a.min(b) } else { k0 * (k0 - 1.0) / k1 }
    }
}

/// Signed distance of the solid cylinder about z with radius `radius` between heights `z0` and
/// `z1`, its two circular edges rounded with `edge` mm.
fn sd_rounded_cylinder(p: &Point3<f64>, radius: f64, z0: f64, z1: f64, edge: f64) -> f64 {
    let rho = (p.x * p.x + p.y * p.y).sqrt();
    let (zc, half) = (0.5 * (z0 + z1), 0.5 * (z1 - z0));
    let qx = rho - (radius - edge);
    let qz = (p.z - zc).abs() - (half - edge);
    let outside = (qx.max(0.0).powi(2) + qz.max(0.0).powi(2)).sqrt();
    outside + qx.max(qz).min(0.0) - edge
}

/// Axis-aligned box of an implicit model and the grid limits for its mesher.
struct ImplicitSpec<'a> {
    field: &'a dyn Fn(&Point3<f64>) -> f64,
    lo: Point3<f64>,
    hi: Point3<f64>,
    target_vertices: usize,
    /// Upper bound on the grid spacing, mm (keeps thin walls at least two cells thick).
    max_spacing: f64,
}

/// Taubin smoothing passes (each one λ step and one μ step) before the final projection.
const RELAX_ITERATIONS: usize = 8;
/// Taubin shrinking factor (Taubin 1995: λ = 0.5 with μ slightly larger in magnitude).
const TAUBIN_LAMBDA: f64 = 0.5;
/// Taubin inflating factor.
const TAUBIN_MU: f64 = -0.53;
/// Newton steps per projection.
const PROJECTION_STEPS: usize = 4;

/// Coarse cells of the narrow band span this many fine cells per axis.
const BAND_BLOCK: u32 = 2;
/// Assumed Lipschitz bound of the blended fields (exact SDFs and their smooth unions are 1-Lipschitz;
/// the ellipsoid and elliptic-torus approximations and the squashed handle stay below this).
const FIELD_LIPSCHITZ: f64 = 2.0;

/// Samples `field` on a regular grid of spacing `h` covering `[lo, hi]` plus a two-cell margin
/// (its origin moved by `shift` cells) and runs surface nets; returns the soup in model
/// coordinates.
///
/// Narrow band: the field is first sampled every `BAND_BLOCK` cells; a block whose corners all
/// have one sign and `|f|` above `FIELD_LIPSCHITZ` times the half block diagonal cannot contain
/// the surface, so its fine samples keep that sign without evaluating the field.
fn surface_nets_soup(field: &dyn Fn(&Point3<f64>) -> f64, lo: &Point3<f64>, hi: &Point3<f64>, h: f64, shift: Vector3<f64>) -> Soup {
    let origin = lo - Vector3::repeat(2.0 * h) + shift * h;
    let blocks = ((hi - lo) / (h * BAND_BLOCK as f64)).map(|e| (e + 4.0 / BAND_BLOCK as f64).ceil() as u32 + 1);
    let dims = blocks * BAND_BLOCK + Vector3::repeat(1);
    let shape = RuntimeShape::<u32, 3>::new([dims.x, dims.y, dims.z]);
    let node = |x: u32, y: u32, z: u32| origin + Vector3::new(x as f64, y as f64, z as f64) * h;

    let coarse_shape = RuntimeShape::<u32, 3>::new([blocks.x + 1, blocks.y + 1, blocks.z + 1]);
    let mut coarse = vec![0.0f64; coarse_shape.usize()];
    for z in 0..=blocks.z {
        for y in 0..=blocks.y {
            for x in 0..=blocks.x {
                coarse[coarse_shape.linearize([x, y, z]) as usize] = field(&node(x * BAND_BLOCK, y * BAND_BLOCK, z * BAND_BLOCK));
            }
        }
    }
    let margin = FIELD_LIPSCHITZ * 0.5 * 3f64.sqrt() * h * BAND_BLOCK as f64;
    // Far blocks keep a value of the right sign; nodes of near blocks get the exact field,
    // each evaluated once.
    let mut sdf = vec![margin as f32; shape.usize()];
    let mut near = vec![false; shape.usize()];
    for bz in 0..blocks.z {
        for by in 0..blocks.y {
            for bx in 0..blocks.x {
                let mut all_outside = true;
                let mut all_inside = true;
                for corner in 0..8u32 {
                    let c = [bx + (corner & 1), by + ((corner >> 1) & 1), bz + ((corner >> 2) & 1)];
                    let v = coarse[coarse_shape.linearize(c) as usize];
                    all_outside &= v > margin;
                    all_inside &= v < -margin;
                }
                if all_outside {
                    continue;
                }
                for z in bz * BAND_BLOCK..=(bz + 1) * BAND_BLOCK {
                    for y in by * BAND_BLOCK..=(by + 1) * BAND_BLOCK {
                        for x in bx * BAND_BLOCK..=(bx + 1) * BAND_BLOCK {
                            let idx = shape.linearize([x, y, z]) as usize;
                            if all_inside {
                                sdf[idx] = -margin as f32;
                            } else {
                                near[idx] = true;
                            }
                        }
                    }
                }
            }
        }
    }
    for (idx, _) in near.iter().enumerate().filter(|(_, is_near)| **is_near) {
        let [x, y, z] = shape.delinearize(idx as u32);
        let mut value = field(&node(x, y, z)) as f32;
        // Surface nets reads the sign with `< 0`; keep exact zeros off the surface.
        if value == 0.0 {
            value = 1e-6;
        }
        sdf[idx] = value;
    }
    let mut buffer = SurfaceNetsBuffer::default();
    surface_nets(&sdf, &shape, [0; 3], [dims.x - 1, dims.y - 1, dims.z - 1], &mut buffer);
    let vertices = buffer.positions.iter().map(|q| origin + Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64) * h).collect();
    let triangles = buffer.indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Soup { vertices, triangles }.compact()
}

/// Newton steps `p ← p - f ∇f / |∇f|²` (forward-difference gradient), each capped at
/// `max_step` mm, until `|f|` is below 1e-7 mm.
fn project_to_surface(field: &dyn Fn(&Point3<f64>) -> f64, p: Point3<f64>, max_step: f64) -> Point3<f64> {
    let e = 1e-5;
    let mut p = p;
    for _ in 0..PROJECTION_STEPS {
        let f = field(&p);
        if f.abs() < 1e-7 {
            break;
        }
        let g = Vector3::new(
            field(&(p + Vector3::new(e, 0.0, 0.0))) - f,
            field(&(p + Vector3::new(0.0, e, 0.0))) - f,
            field(&(p + Vector3::new(0.0, 0.0, e))) - f,
        ) / e;
        let g2 = g.norm_squared();
        if g2 < 1e-18 {
            break;
        }
        let mut step = g * (f / g2);
        let len = step.norm();
        if len > max_step {
            step *= max_step / len;
        }
        p -= step;
    }
    p
}

/// Grid origin shifts, in cells, tried in turn until surface nets yields a 2-manifold.
const GRID_SHIFTS: [[f64; 3]; 8] = [
    [0.0, 0.0, 0.0],
    [0.37, 0.21, 0.29],
    [0.61, 0.43, 0.13],
    [0.19, 0.71, 0.53],
    [0.83, 0.11, 0.67],
    [0.47, 0.89, 0.41],
    [0.07, 0.33, 0.91],
    [0.73, 0.59, 0.79],
];

/// Whether every edge has exactly two triangles with opposite directions and the triangles
/// around every vertex form one closed fan (a closed, oriented 2-manifold).
fn is_two_manifold(soup: &Soup) -> bool {
    let mut directed: Vec<(u32, u32)> = soup.triangles.iter().flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]).collect();
    directed.sort_unstable();
    if directed.windows(2).any(|w| w[0] == w[1]) {
        return false;
    }
    if directed.iter().any(|&(a, b)| directed.binary_search(&(b, a)).is_err()) {
        return false;
    }
    // Link of each vertex: the opposite edges of its triangles must chain into one cycle.
    let mut link: Vec<Vec<(u32, u32)>> = vec![Vec::new(); soup.vertices.len()];
    for t in &soup.triangles {
        for k in 0..3 {
            link[t[k] as usize].push((t[(k + 1) % 3], t[(k + 2) % 3]));
        }
    }
    link.iter_mut().all(|edges| {
        if edges.is_empty() {
            return true;
        }
        edges.sort_unstable();
        let start = edges[0].0;
        let mut current = edges[0].1;
        let mut steps = 1;
        while current != start {
            match edges.binary_search_by_key(&current, |e| e.0) {
                Ok(i) => current = edges[i].1,
                Err(_) => return false,
            }
            steps += 1;
            if steps > edges.len() {
                return false;
            }
        }
        steps == edges.len()
    })
}

/// One uniform Laplacian step: each vertex moves `factor` of the way to its neighbours' centroid.
fn laplacian_step(vertices: &[Point3<f64>], nbrs: &[Vec<u32>], factor: f64) -> Vec<Point3<f64>> {
    vertices
        .iter()
        .zip(nbrs)
        .map(|(p, list)| {
            if list.is_empty() {
                return *p;
            }
            let sum: Vector3<f64> = list.iter().map(|&j| vertices[j as usize].coords).sum();
            p + (sum / list.len() as f64 - p.coords) * factor
        })
        .collect()
}

/// Meshes the zero level set of `spec.field` with about `spec.target_vertices` vertices.
fn mesh_implicit(spec: &ImplicitSpec) -> Soup {
    // A coarse pass measures how many surface-nets vertices a spacing yields (∝ 1/h²).
    let diag = (spec.hi - spec.lo).norm();
    let h0 = diag / 64.0;
    let coarse = surface_nets_soup(spec.field, &spec.lo, &spec.hi, h0, Vector3::zeros());
    let h = (h0 * (coarse.vertices.len() as f64 / spec.target_vertices as f64).sqrt()).min(spec.max_spacing);
    // Where a grid plane grazes the flank of a tube or a crest, the solid crosses it in a sliver
    // thinner than a cell and surface nets joins two sheets at one vertex pair (non-manifold).
    // That depends on where the grid planes fall, so a failing grid is shifted by a fixed
    // fraction of a cell and meshed again.
    let mut soup = Soup::default();
    for shift in GRID_SHIFTS {
        soup = surface_nets_soup(spec.field, &spec.lo, &spec.hi, h, Vector3::from(shift));
        if is_two_manifold(&soup) {
            break;
        }
    }
    let mut soup = soup.orient_outward();

    // Taubin λ|μ smoothing evens out the surface-nets triangles without shrinking, then
    // Newton projection puts every vertex back on the level set.
    let nbrs = soup.neighbours();
    for _ in 0..RELAX_ITERATIONS {
        for factor in [TAUBIN_LAMBDA, TAUBIN_MU] {
            soup.vertices = laplacian_step(&soup.vertices, &nbrs, factor);
        }
    }
    soup.vertices = soup.vertices.iter().map(|p| project_to_surface(spec.field, *p, h)).collect();
    soup
}

/// Radius of the mug's rolled lip, mm.
const LIP_RADIUS: f64 = 3.2;

fn mug(budget: f64) -> Soup {
    // The wall is everything within half the thickness of a centre line in the (ρ, z) half
    // plane: along the bottom from the axis, round a corner, up to the rim. Offsetting the line
    // gives a uniform 5 mm wall; a rolled lip rounds the rim.
    let (wall, radius, corner, height) = (5.0, 38.5, 7.0, 95.0);
    let (z_bottom, z_top) = (0.5 * wall, height - 0.5 * wall);
    let handle = TorusY { centre: p3(45.0, 0.0, 50.0), major: 24.0, tube_in_plane: 4.8, tube_y: 7.0 };
    let field = |p: &Point3<f64>| {
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        let (rc, zc) = (radius - corner, z_bottom + corner);
        // Exact distance to the three pieces: bottom segment, corner quarter arc, wall segment
        // (outside its quarter, the arc's nearest point is an end shared with a segment).
        let to_bottom = ((rho - rho.min(rc)).powi(2) + (p.z - z_bottom).powi(2)).sqrt();
        let to_wall = ((rho - radius).powi(2) + (p.z - p.z.clamp(zc, z_top)).powi(2)).sqrt();
        let (dr, dz) = (rho - rc, p.z - zc);
        let to_corner = if dr >= 0.0 && dz <= 0.0 { ((dr * dr + dz * dz).sqrt() - corner).abs() } else { f64::INFINITY };
        let to_centre_line = to_bottom.min(to_wall).min(to_corner);
        // Rolled lip: a bead a little thicker than the wall keeps the rim crest wide on the grid.
        let bead = {
            let (dr, dz) = (rho - radius, p.z - (height - LIP_RADIUS));
            (dr * dr + dz * dz).sqrt() - LIP_RADIUS
        };
        let body = smooth_union(&[to_centre_line - 0.5 * wall, bead], 1.5);
        // Keep only the part of the handle ring beyond the middle of the wall.
        let ring = smooth_max(handle.sd(p), radius + 1.5 - p.x, 0.5);
        smooth_union(&[body, ring], 2.5)
    };
    mesh_implicit(&ImplicitSpec {
        field: &field,
        lo: p3(-41.0, -41.0, 0.0),
        hi: p3(75.0, 41.0, 95.0),
        target_vertices: budgeted(MUG_TARGET_VERTICES, budget),
        max_spacing: 1.3,
    })
}

/// Lobes round the teapot's melon-ribbed body.
const MELON_RIBS: f64 = 10.0;
/// Half the radial depth of those lobes, mm.
const MELON_RIB_DEPTH: f64 = 1.5;

fn teapot(budget: f64) -> Soup {
    let body = Ellipsoid::new(p3(0.0, 0.0, 48.0), [62.0, 62.0, 48.0], [0.0; 3]);
    // Lid and knob sink into what they sit on, so each meets it at a steep angle (an overhang
    // would leave a crevice thinner than the grid).
    let lid = Ellipsoid::new(p3(0.0, 0.0, 86.0), [34.0, 34.0, 16.0], [0.0; 3]);
    let knob = Ellipsoid::new(p3(0.0, 0.0, 104.0), [8.0, 8.0, 6.5], [0.0; 3]);
    let spout = Tube::new([p3(42.0, 0.0, 30.0), p3(70.0, 0.0, 40.0), p3(86.0, 0.0, 64.0), p3(100.0, 0.0, 88.0)], &[13.0, 10.0, 7.5, 6.2]);
    let handle = TorusY { centre: p3(-70.0, 0.0, 56.0), major: 24.0, tube_in_plane: 5.5, tube_y: 7.0 };
    let field = |p: &Point3<f64>| {
        // Melon ribs: ten shallow lobes round the body, faded out towards the axis so that the
        // field stays smooth there.
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        let ribs = MELON_RIB_DEPTH * (MELON_RIBS * p.y.atan2(p.x)).cos() * smootherstep((rho - 12.0) / 24.0);
        let pot = smooth_max(body.sd(p) - ribs, 4.0 - p.z, 2.0);
        let top = smooth_union(&[lid.sd(p), knob.sd(p)], 1.5);
        let spout = spout.sd(p);
        let ring = smooth_max(handle.sd(p), p.x + 55.0, 0.5);
        smooth_union(&[smooth_union(&[pot, top], 2.0), spout, ring], 3.0)
    };
    mesh_implicit(&ImplicitSpec {
        field: &field,
        lo: p3(-101.0, -64.0, 2.0),
        hi: p3(108.0, 64.0, 112.0),
        target_vertices: budgeted(TEAPOT_TARGET_VERTICES, budget),
        max_spacing: 2.0,
    })
}

fn hammer(budget: f64) -> Soup {
    // Oval handle: a straight tube in a frame squashed along y, flared at the butt.
    let handle =
        Tube::new([p3(0.0, 0.0, 0.0), p3(0.0, 0.0, 90.0), p3(0.0, 0.0, 180.0), p3(0.0, 0.0, 274.0)], &[15.5, 13.0, 12.0, 11.2, 10.8, 10.5]);
    let claw = Tube::new(
        [p3(-2.0, 0.0, 286.0), p3(-36.0, 0.0, 290.0), p3(-60.0, 0.0, 279.0), p3(-76.0, 0.0, 262.0)],
        &[12.0, 10.0, 7.5, 5.5, 4.5],
    );
    let field = |p: &Point3<f64>| {
        let squashed = p3(p.x, p.y / 0.72, p.z);
        let grip = handle.sd(&squashed) * 0.72;
        // Striking side: a round bar along x with rounded edges.
        let bar = {
            let q = p3(p.y, p.z - 286.0, p.x - 27.0);
            sd_rounded_cylinder(&q, 13.5, -27.0, 27.0, 3.0)
        };
        let claw = claw.sd(p);
        smooth_union(&[grip, smooth_union(&[bar, claw], 3.0)], 3.0)
    };
    mesh_implicit(&ImplicitSpec {
        field: &field,
        lo: p3(-80.0, -17.0, -17.0),
        hi: p3(56.0, 17.0, 301.0),
        target_vertices: budgeted(TARGET_VERTICES, budget),
        max_spacing: 2.0,
    })
}

fn rubber_duck(budget: f64) -> Soup {
    let body = Ellipsoid::new(p3(0.0, 0.0, 30.0), [48.0, 36.0, 30.0], [0.0; 3]);
    let chest = Ellipsoid::new(p3(18.0, 0.0, 36.0), [28.0, 30.0, 26.0], [0.0; 3]);
    let tail = Ellipsoid::new(p3(-42.0, 0.0, 46.0), [17.0, 14.0, 9.0], [0.0, -35.0_f64, 0.0]);
    let head_centre = p3(28.0, 0.0, 72.0);
    let head = Ellipsoid::new(head_centre, [23.0, 22.0, 23.0], [0.0; 3]);
    let beak = Ellipsoid::new(p3(52.0, 0.0, 67.0), [14.0, 11.0, 5.0], [0.0, 8.0, 0.0]);
    let wing_l = Ellipsoid::new(p3(-6.0, 33.0, 36.0), [24.0, 6.0, 13.0], [8.0, -12.0, 4.0]);
    let wing_r = Ellipsoid::new(p3(-6.0, -33.0, 36.0), [24.0, 6.0, 13.0], [-8.0, -12.0, -4.0]);
    let eye = |side: f64| {
        let dir = Vector3::new(0.62, side * 0.5, 0.6).normalize();
        Ellipsoid::new(head.surface_point(dir) - dir * 1.5, [3.6, 3.6, 3.6], [0.0; 3])
    };
    let (eye_l, eye_r) = (eye(1.0), eye(-1.0));
    let field = |p: &Point3<f64>| {
        let trunk = smooth_union(&[body.sd(p), chest.sd(p), tail.sd(p)], 6.0);
        let trunk = smooth_max(trunk, 3.0 - p.z, 3.0);
        let wings = smooth_union(&[trunk, wing_l.sd(p), wing_r.sd(p)], 2.5);
        let head = smooth_union(&[head.sd(p), eye_l.sd(p), eye_r.sd(p)], 1.0);
        let head = smooth_union(&[head, beak.sd(p)], 2.0);
        smooth_union(&[wings, head], 8.0)
    };
    mesh_implicit(&ImplicitSpec {
        field: &field,
        lo: p3(-62.0, -44.0, 0.0),
        hi: p3(68.0, 44.0, 98.0),
        target_vertices: budgeted(TARGET_VERTICES, budget),
        max_spacing: 2.0,
    })
}

fn teddy_bear(budget: f64) -> Soup {
    let s = 0.8;
    let e = |c: [f64; 3], r: [f64; 3], rpy: [f64; 3]| Ellipsoid::new(p3(c[0] * s, c[1] * s, c[2] * s), r.map(|v| v * s), rpy);
    let rc = |a: [f64; 3], r1: f64, b: [f64; 3], r2: f64| {
        RoundCone::new(p3(a[0] * s, a[1] * s, a[2] * s), r1 * s, p3(b[0] * s, b[1] * s, b[2] * s), r2 * s)
    };
    // Limbs leave the body and each other at wide angles: surfaces running close and parallel
    // would leave crevices thinner than the grid.
    let body = e([0.0, 0.0, 50.0], [31.0, 35.0, 42.0], [0.0, 8.0, 0.0]);
    let belly = e([14.0, 0.0, 42.0], [20.0, 26.0, 28.0], [0.0; 3]);
    let head = e([6.0, 0.0, 114.0], [29.0, 31.0, 28.0], [0.0; 3]);
    let muzzle = e([30.0, 0.0, 106.0], [13.0, 15.0, 11.0], [0.0; 3]);
    let nose = e([42.5, 0.0, 111.0], [4.5, 6.5, 4.5], [0.0; 3]);
    let ear_l = e([0.0, 24.0, 138.0], [6.5, 11.0, 11.0], [-30.0, 0.0, 0.0]);
    let ear_r = e([0.0, -24.0, 138.0], [6.5, 11.0, 11.0], [30.0, 0.0, 0.0]);
    let eye_l = e([30.0, 11.0, 121.0], [3.2, 3.2, 3.2], [0.0; 3]);
    let eye_r = e([30.0, -11.0, 121.0], [3.2, 3.2, 3.2], [0.0; 3]);
    let arm_l = rc([2.0, 24.0, 76.0], 12.0, [28.0, 50.0, 56.0], 10.5);
    let arm_r = rc([2.0, -24.0, 76.0], 12.0, [28.0, -50.0, 56.0], 10.5);
    let leg_l = rc([8.0, 12.0, 20.0], 16.0, [46.0, 30.0, 15.0], 13.5);
    let leg_r = rc([8.0, -12.0, 20.0], 16.0, [46.0, -30.0, 15.0], 13.5);
    let foot_l = e([52.0, 32.0, 16.0], [8.0, 13.5, 15.5], [0.0, 0.0, 25.0]);
    let foot_r = e([52.0, -32.0, 16.0], [8.0, 13.5, 15.5], [0.0, 0.0, -25.0]);
    let field = |p: &Point3<f64>| {
        let torso = smooth_union(&[body.sd(p), belly.sd(p)], 4.0 * s);
        let face = smooth_union(&[muzzle.sd(p), nose.sd(p)], 1.5 * s);
        let head = smooth_union(&[head.sd(p), face], 3.0 * s);
        let head = smooth_union(&[head, ear_l.sd(p), ear_r.sd(p), eye_l.sd(p), eye_r.sd(p)], 1.5 * s);
        let legs = [smooth_union(&[leg_l.sd(p), foot_l.sd(p)], 2.5 * s), smooth_union(&[leg_r.sd(p), foot_r.sd(p)], 2.5 * s)];
        let limbs = [arm_l.sd(p), arm_r.sd(p), legs[0], legs[1]];
        let bear = smooth_union(&[torso, limbs[0], limbs[1], limbs[2], limbs[3]], 3.0 * s);
        let bear = smooth_union(&[bear, head], 5.0 * s);
        smooth_max(bear, 1.0 - p.z, 2.0)
    };
    mesh_implicit(&ImplicitSpec {
        field: &field,
        lo: p3(-30.0, -56.0, 0.0),
        hi: p3(56.0, 56.0, 123.0),
        target_vertices: budgeted(TARGET_VERTICES, budget),
        max_spacing: 2.0,
    })
}

fn toy_turtle(budget: f64) -> Soup {
    // A dome cut flat underneath; neck, flippers and tail cross its near-vertical side steeply,
    // so no two surfaces run close and parallel (which would leave sub-cell crevices).
    let shell = Ellipsoid::new(p3(0.0, 0.0, 12.0), [55.0, 42.0, 30.0], [0.0; 3]);
    // Scutes: low domes whose spheres sit just under the shell surface.
    let scute = |dir: Vector3<f64>, r: f64| {
        let dir = dir.normalize();
        Ellipsoid::new(shell.surface_point(dir) - dir * (r - 3.0), [r, r, r], [0.0; 3])
    };
    let scutes = [
        scute(Vector3::new(0.0, 0.0, 1.0), 14.0),
        scute(Vector3::new(0.55, 0.0, 1.0), 12.0),
        scute(Vector3::new(-0.55, 0.0, 1.0), 12.0),
        scute(Vector3::new(0.3, 0.75, 1.0), 11.0),
        scute(Vector3::new(0.3, -0.75, 1.0), 11.0),
        scute(Vector3::new(-0.3, 0.75, 1.0), 11.0),
        scute(Vector3::new(-0.3, -0.75, 1.0), 11.0),
    ];
    let neck = RoundCone::new(p3(40.0, 0.0, 14.0), 9.5, p3(64.0, 0.0, 20.0), 9.0);
    let head = Ellipsoid::new(p3(70.0, 0.0, 22.0), [14.0, 11.0, 10.0], [0.0, -10.0, 0.0]);
    // Eyes centred on the head surface meet it at right angles (no crevice).
    let eye = |side: f64| {
        let dir = Vector3::new(0.55, side * 0.6, 0.58).normalize();
        Ellipsoid::new(head.surface_point(dir), [3.2, 3.2, 3.2], [0.0; 3])
    };
    let (eye_l, eye_r) = (eye(1.0), eye(-1.0));
    let flipper = |x: f64, y: f64, yaw: f64, len: f64| Ellipsoid::new(p3(x, y, 11.0), [len, 9.5, 5.0], [0.0, 0.0, yaw]);
    let flippers = [
        flipper(40.0, 36.0, 50.0, 22.0),
        flipper(40.0, -36.0, -50.0, 22.0),
        flipper(-38.0, 32.0, -45.0, 16.0),
        flipper(-38.0, -32.0, 45.0, 16.0),
    ];
    let tail = RoundCone::new(p3(-48.0, 0.0, 10.0), 6.5, p3(-63.0, 0.0, 8.0), 4.0);
    let field = |p: &Point3<f64>| {
        let mut parts = [shell.sd(p); 8];
        for (slot, e) in parts[1..].iter_mut().zip(&scutes) {
            *slot = e.sd(p);
        }
        let carapace = smooth_max(smooth_union(&parts, 1.5), 4.0 - p.z, 3.0);
        let head = smooth_union(&[head.sd(p), eye_l.sd(p), eye_r.sd(p)], 1.2);
        let head = smooth_union(&[neck.sd(p), head], 2.5);
        let f = |i: usize| flippers[i].sd(p);
        smooth_union(&[carapace, f(0), f(1), f(2), f(3), tail.sd(p), head], 3.0)
    };
    mesh_implicit(&ImplicitSpec {
        field: &field,
        lo: p3(-68.0, -60.0, 2.0),
        hi: p3(86.0, 60.0, 46.0),
        target_vertices: budgeted(TARGET_VERTICES, budget),
        max_spacing: 2.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3 as V3};
    use std::sync::OnceLock;

    /// Budget scale of the test meshes: full generation takes seconds in a debug build, so the
    /// tests check every model at 15% of its budget (the same code path; the implicit models'
    /// grid spacing is capped, so they stay at 8k–18k vertices and the mug near full size).
    const TEST_BUDGET: f64 = 0.15;

    fn test_models() -> &'static [GeneratedMesh] {
        static MODELS_AT_TEST_BUDGET: OnceLock<Vec<GeneratedMesh>> = OnceLock::new();
        MODELS_AT_TEST_BUDGET.get_or_init(|| bundled_models_scaled(TEST_BUDGET))
    }

    fn bbox_diagonal(mesh: &GeneratedMesh) -> f64 {
        let mut lo = mesh.vertices[0];
        let mut hi = mesh.vertices[0];
        for p in &mesh.vertices {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        (hi - lo).norm()
    }

    /// Asserts the mesh invariants the brief asks for; returns (boundary edges, Euler characteristic).
    fn check_mesh(mesh: &GeneratedMesh, kind: SurfaceKind) -> (usize, i64) {
        let name = mesh.name;
        let n = mesh.vertices.len() as u32;
        let mut min_area = f64::INFINITY;
        for t in &mesh.triangles {
            assert!(t.iter().all(|&i| i < n), "{name}: triangle {t:?} out of range");
            assert!(t[0] != t[1] && t[1] != t[2] && t[2] != t[0], "{name}: repeated index in {t:?}");
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
            min_area = min_area.min(0.5 * (b - a).cross(&(c - a)).norm());
        }
        assert!(min_area > 1e-3, "{name}: degenerate triangle of area {min_area:e} mm²");

        // No duplicate vertices and no degenerate faces in the OBJ text as the crate's loader
        // reads it (six decimals parsed as f32, then bit-equal positions merged).
        let read_back: Vec<[f32; 3]> = mesh
            .to_obj_string()
            .lines()
            .filter_map(|l| l.strip_prefix("v "))
            .map(|l| {
                let c: Vec<f32> = l.split(' ').map(|x| x.parse().unwrap_or(f32::NAN)).collect();
                [c[0], c[1], c[2]]
            })
            .collect();
        assert_eq!(read_back.len(), mesh.vertices.len());
        let mut keys: Vec<[u32; 3]> = read_back.iter().map(|c| c.map(f32::to_bits)).collect();
        keys.sort_unstable();
        assert!(keys.windows(2).all(|w| w[0] != w[1]), "{name}: duplicate vertices in the OBJ text");
        let min_area_read = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| V3::from(read_back[i as usize].map(f64::from)));
                0.5 * (b - a).cross(&(c - a)).norm()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(min_area_read > 1e-3, "{name}: degenerate triangle of area {min_area_read:e} mm² in the OBJ text");
        let text = mesh.to_obj_string();
        assert!(!text.contains("-0.000000 ") && !text.contains("-0.000000\n"), "{name}: negative zero in the OBJ text");

        // Directed edges appear once (consistent winding); undirected edges at most twice.
        let mut directed: Vec<(u32, u32)> = mesh.triangles.iter().flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]).collect();
        directed.sort_unstable();
        assert!(directed.windows(2).all(|w| w[0] != w[1]), "{name}: a directed edge is used twice");
        let mut undirected: Vec<(u32, u32)> = directed.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
        undirected.sort_unstable();
        let mut boundary = 0;
        let mut n_edges = 0;
        let mut i = 0;
        while i < undirected.len() {
            let mut j = i;
            while j < undirected.len() && undirected[j] == undirected[i] {
                j += 1;
            }
            assert!(j - i <= 2, "{name}: edge {:?} has {} faces", undirected[i], j - i);
            boundary += usize::from(j - i == 1);
            n_edges += 1;
            i = j;
        }

        // One connected component.
        let mut parent: Vec<u32> = (0..n).collect();
        fn root(parent: &mut [u32], mut x: u32) -> u32 {
            while parent[x as usize] != x {
                parent[x as usize] = parent[parent[x as usize] as usize];
                x = parent[x as usize];
            }
            x
        }
        for t in &mesh.triangles {
            for k in 0..2 {
                let (a, b) = (root(&mut parent, t[k]), root(&mut parent, t[k + 1]));
                parent[a as usize] = b;
            }
        }
        let roots = (0..n).filter(|&v| root(&mut parent, v) == v).count();
        assert_eq!(roots, 1, "{name}: {roots} connected components");

        let diag = bbox_diagonal(mesh);
        assert!((50.0..=400.0).contains(&diag), "{name}: bounding-box diagonal {diag} mm");

        let soup = Soup { vertices: mesh.vertices.clone(), triangles: mesh.triangles.clone() };
        match kind {
            SurfaceKind::Closed => {
                assert_eq!(boundary, 0, "{name}: closed model has boundary edges");
                assert!(is_two_manifold(&soup), "{name}: not a closed 2-manifold");
                let volume = soup.signed_volume();
                assert!(volume > 0.0, "{name}: signed volume {volume} is not positive");
            }
            SurfaceKind::OpenShell => {
                assert!(boundary > 0, "{name}: open shell without boundary");
                // Shells of revolution about z: faces point away from the axis.
                let outward: f64 = mesh
                    .triangles
                    .iter()
                    .map(|t| {
                        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
                        let n = (b - a).cross(&(c - a));
                        let centroid = (a.coords + b.coords + c.coords) / 3.0;
                        n.x * centroid.x + n.y * centroid.y
                    })
                    .sum();
                assert!(outward > 0.0, "{name}: faces point into the shell");
            }
        }
        (boundary, n as i64 - n_edges as i64 + mesh.triangles.len() as i64)
    }

    #[test]
    fn every_model_at_test_budget_is_a_valid_outward_mesh_of_expected_topology() {
        let models = test_models();
        assert_eq!(models.len(), 12);
        for mesh in models {
            let kind = bundled_model_kind(mesh.name).unwrap_or(SurfaceKind::Closed);
            let (_, euler) = check_mesh(mesh, kind);
            // χ = 2 - 2 genus for closed models (the handles of the mug and the teapot make a
            // genus-1 surface); a disk has χ = 1 and an annulus χ = 0.
            let expected = match mesh.name {
                "mug" | "teapot" | "funnel" => 0,
                "vase" => 1,
                _ => 2,
            };
            assert_eq!(euler, expected, "{}: Euler characteristic", mesh.name);
            assert!(mesh.vertices.len() >= 4_000, "{}: {} vertices", mesh.name, mesh.vertices.len());
        }
    }

    #[test]
    fn generation_is_deterministic_bit_for_bit() {
        let first = test_models();
        let second = bundled_models_scaled(TEST_BUDGET);
        assert_eq!(first.len(), second.len());
        for (a, b) in first.iter().zip(&second) {
            assert_eq!(a.name, b.name);
            assert_eq!(a.triangles, b.triangles, "{}: triangles differ", a.name);
            let bits =
                |m: &GeneratedMesh| -> Vec<[u64; 3]> { m.vertices.iter().map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]).collect() };
            assert_eq!(bits(a), bits(b), "{}: vertex bits differ", a.name);
            assert_eq!(a.to_obj_string(), b.to_obj_string());
        }
    }

    #[test]
    fn bundled_budgets_are_within_20k_to_100k_vertices() {
        for target in [TARGET_VERTICES, MUG_TARGET_VERTICES, TEAPOT_TARGET_VERTICES] {
            assert!((20_000..=100_000).contains(&budgeted(target, 1.0)));
        }
        // Parametric models hit their budget closely; the apple is cheap to build at full size.
        let apple = generate_model("apple").unwrap_or_else(|| panic!("apple is a bundled model"));
        let n = apple.vertices.len();
        assert!((TARGET_VERTICES * 95 / 100..=TARGET_VERTICES * 105 / 100).contains(&n), "apple: {n}");
        check_mesh(&apple, SurfaceKind::Closed);
        // The budget scale reaches the implicit models too (until the spacing cap).
        let duck = test_models().iter().find(|m| m.name == "rubber_duck").map(|m| m.vertices.len());
        assert!(duck.is_some_and(|n| (8_000..=12_000).contains(&n)), "duck at test budget: {duck:?}");
    }

    #[test]
    fn names_are_unique_and_lookups_agree() {
        let names = bundled_model_names();
        let mut sorted = names.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len());
        assert_eq!(bundled_model_kind("vase"), Some(SurfaceKind::OpenShell));
        assert_eq!(bundled_model_kind("mug"), Some(SurfaceKind::Closed));
        assert!(generate_model("no_such_model").is_none());
        for (mesh, name) in test_models().iter().zip(&names) {
            assert_eq!(mesh.name, *name);
        }
    }

    /// Principal curvatures (k1 >= k2, convex positive) of the quadric fit
    /// z = a x² + b x y + c y² to the `k` nearest vertices of `centre`, in a frame whose z is
    /// the outward normal `normal` (method §VI).
    fn quadric_curvatures(vertices: &[Point3<f64>], centre: usize, normal: V3<f64>, k: usize) -> (f64, f64) {
        let p0 = vertices[centre];
        let mut order: Vec<usize> = (0..vertices.len()).filter(|&i| i != centre).collect();
        order.sort_by(|&i, &j| (vertices[i] - p0).norm_squared().total_cmp(&(vertices[j] - p0).norm_squared()));
        let u = normal.cross(&V3::x()).try_normalize(1e-6).unwrap_or_else(|| normal.cross(&V3::y()).normalize());
        let v = normal.cross(&u);
        let mut ata = Matrix3::zeros();
        let mut atb = V3::zeros();
        for &i in order.iter().take(k) {
            let d = vertices[i] - p0;
            let (x, y, z) = (d.dot(&u), d.dot(&v), d.dot(&normal));
            let row = V3::new(x * x, x * y, y * y);
            ata += row * row.transpose();
            atb += row * z;
        }
        let sol = ata.lu().solve(&atb).unwrap_or_else(V3::zeros);
        let (a, b, c) = (sol.x, sol.y, sol.z);
        let root = ((a - c).powi(2) + b * b).sqrt();
        (-(a + c) + root, -(a + c) - root)
    }

    #[test]
    fn implicit_sphere_vertices_lie_on_it_and_fit_its_curvature() {
        let radius = 25.0;
        let field = |p: &Point3<f64>| p.coords.norm() - radius;
        let soup = mesh_implicit(&ImplicitSpec {
            field: &field,
            lo: p3(-radius, -radius, -radius),
            hi: p3(radius, radius, radius),
            target_vertices: 6_000,
            max_spacing: 2.0,
        });
        assert!(is_two_manifold(&soup));
        assert!(soup.signed_volume() > 0.0);
        let exact = 4.0 / 3.0 * PI * radius.powi(3);
        assert!((soup.signed_volume() / exact - 1.0).abs() < 0.01);
        let worst = soup.vertices.iter().map(|p| (p.coords.norm() - radius).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-6, "vertex off the sphere by {worst} mm");
        for centre in (0..soup.vertices.len()).step_by(soup.vertices.len() / 25) {
            let normal = soup.vertices[centre].coords.normalize();
            for k in [30, 50, 70] {
                let (k1, k2) = quadric_curvatures(&soup.vertices, centre, normal, k);
                assert!((k1 - 0.04).abs() < 0.001 && (k2 - 0.04).abs() < 0.001, "k{k}: ({k1}, {k2})");
            }
        }
    }

    #[test]
    fn swept_sphere_and_torus_fit_their_curvatures_including_the_poles() {
        let radius = 20.0;
        let sphere = |t: f64, phi: f64| {
            let theta = PI * t;
            revolve([radius * theta.sin(), -radius * theta.cos()], phi)
        };
        let soup = tessellate_sweep(&sphere, End::Pole, End::Pole, 6_000).orient_outward();
        assert!(is_two_manifold(&soup));
        assert!((soup.vertices.len() as f64 / 6_000.0 - 1.0).abs() < 0.05);
        for centre in (0..soup.vertices.len()).step_by(soup.vertices.len() / 25).chain([0, soup.vertices.len() - 1]) {
            let normal = soup.vertices[centre].coords.normalize();
            let (k1, k2) = quadric_curvatures(&soup.vertices, centre, normal, 50);
            assert!((k1 - 0.05).abs() < 0.001 && (k2 - 0.05).abs() < 0.001, "vertex {centre}: ({k1}, {k2})");
        }
        // Outer equator of a torus (R = 40, r = 10): k1 = 1/r, k2 = 1/(R + r). Edges of about
        // 0.9 mm keep the 30-neighbour patch small against r (the fit's own bias grows as
        // (patch / r)²).
        let torus = |t: f64, phi: f64| {
            let a = TAU * t;
            revolve([40.0 + 10.0 * a.cos(), 10.0 * a.sin()], phi)
        };
        let soup = tessellate_sweep(&torus, End::Open, End::Open, 24_000);
        let centre = (0..soup.vertices.len()).max_by(|&i, &j| soup.vertices[i].x.total_cmp(&soup.vertices[j].x)).unwrap_or(0);
        let (k1, k2) = quadric_curvatures(&soup.vertices, centre, V3::x(), 30);
        assert!((k1 - 0.1).abs() < 0.002 && (k2 - 0.02).abs() < 0.001, "torus: ({k1}, {k2})");
    }

    #[test]
    fn zip_rings_emits_one_triangle_per_ring_vertex() {
        let ring = |start: u32, n: u32, offset: f64| -> Vec<(u32, f64)> {
            (0..n).map(|j| (start + j, TAU * (j as f64 + offset) / n as f64)).collect()
        };
        let mut tris = Vec::new();
        zip_rings(&ring(0, 7, 0.0), &ring(7, 11, 0.5), &mut tris);
        assert_eq!(tris.len(), 18);
        let mut fan = Vec::new();
        zip_rings(&[(0, 0.0)], &ring(1, 9, 0.0), &mut fan);
        assert_eq!(fan.len(), 9);
        assert!(fan.iter().all(|t| t[0] == 0));
    }

    #[test]
    fn bspline_interpolates_its_end_points_and_bowl_profile_closes_on_the_axis() {
        let spline = CubicBSpline::new(&[[0.0, 0.0], [1.0, 0.0], [2.0, 1.0], [3.0, 3.0], [4.0, 3.0]]);
        assert_eq!(spline.eval(0.0), [0.0, 0.0]);
        let end = spline.eval(1.0);
        assert!((end[0] - 4.0).abs() < 1e-12 && (end[1] - 3.0).abs() < 1e-12);
        // A straight control polygon gives a straight curve.
        let line = CubicBSpline::new(&[[0.0, 0.0], [1.0, 2.0], [2.0, 4.0], [3.0, 6.0], [4.0, 8.0]]);
        let mid = line.eval(0.37);
        assert!((mid[1] - 2.0 * mid[0]).abs() < 1e-12);

        let mut profile = ArcProfile::start(0.0, 1.0, 0.0);
        profile.line(10.0).arc(5.0, 90.0).arc(5.0, 90.0).line_to_axis();
        let [x, y] = profile.eval(1.0);
        assert!(x.abs() < 1e-9 && (y - 11.0).abs() < 1e-9, "profile ends at ({x}, {y})");
        assert!((profile.length - (10.0 + 5.0 * PI + 10.0)).abs() < 1e-9);
    }

    #[test]
    fn smooth_union_lies_between_min_minus_k_ln_n_and_min() {
        let ds = [3.0, 3.5, 10.0];
        let u = smooth_union(&ds, 1.0);
        assert!(u < 3.0 && u > 3.0 - 3f64.ln());
        assert!((smooth_union(&[0.0, 100.0], 1.0)).abs() < 1e-12);
        assert!((smooth_max(2.0, -50.0, 0.5) - 2.0).abs() < 1e-12);
        // The tube's field is the distance to its centre line minus the radius.
        let tube = Tube::new([p3(0.0, 0.0, 0.0), p3(0.0, 0.0, 10.0), p3(0.0, 0.0, 20.0), p3(0.0, 0.0, 30.0)], &[4.0, 4.0]);
        assert!((tube.sd(&p3(7.0, 0.0, 13.0)) - 3.0).abs() < 1e-9);
        assert!((tube.sd(&p3(0.0, 0.0, 36.0)) - 2.0).abs() < 1e-9);
    }

    #[test]
    fn two_manifold_check_rejects_a_bow_tie() {
        let tetra = |o: f64| -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
            (
                vec![p3(o, 0.0, 0.0), p3(o + 1.0, 0.0, 0.0), p3(o, 1.0, 0.0), p3(o, 0.0, 1.0)],
                vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            )
        };
        let (vertices, triangles) = tetra(0.0);
        let one = Soup { vertices, triangles };
        assert!(is_two_manifold(&one));
        assert!((one.signed_volume() - 1.0 / 6.0).abs() < 1e-12);
        // Two tetrahedra sharing vertex 0 only: edges are fine, the vertex is not.
        let (mut vertices, mut triangles) = tetra(0.0);
        let (v2, t2) = tetra(-1.0);
        vertices.extend(v2.iter().skip(1).map(|p| p3(-p.x, -p.y, -p.z)));
        triangles.extend(t2.iter().map(|t| t.map(|i| if i == 0 { 0 } else { i + 3 })));
        assert!(!is_two_manifold(&Soup { vertices, triangles }));
    }

    #[test]
    fn write_obj_writes_the_header_and_one_based_faces_and_leaves_no_temp_file() {
        let mesh = GeneratedMesh {
            name: "tetra",
            description: "unit tetrahedron",
            vertices: vec![p3(0.0, 0.0, 0.0), p3(1.0, 0.0, 0.0), p3(0.0, 1.0, 0.0), p3(0.0, 0.0, 1.0)],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        };
        let dir = crate::io::test_scratch("generate");
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("temp dir: {e}"));
        let path = dir.join("tetra.obj");
        write_obj(&mesh, &path).unwrap_or_else(|e| panic!("write_obj: {e}"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read back: {e}"));
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "# tactus bundled model tetra: unit tetrahedron; regenerate with `tactus assets generate`");
        assert_eq!(lines.iter().filter(|l| l.starts_with("v ")).count(), 4);
        assert_eq!(lines.iter().filter(|l| l.starts_with("f ")).count(), 4);
        assert!(lines.contains(&"v 1.000000 0.000000 0.000000"));
        assert!(lines.contains(&"f 1 3 2"));
        let leftovers: Vec<_> =
            std::fs::read_dir(&dir).map(|entries| entries.flatten().map(|e| e.file_name()).collect()).unwrap_or_default();
        assert_eq!(leftovers, vec![std::ffi::OsString::from("tetra.obj")]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
