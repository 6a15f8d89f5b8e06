//! The `tactus.touch.v1` file: three ordered data curves through one contact point, in the
//! sensor's frame, in millimetres; and the ground-truth file written beside simulated touches.
//!
//! ```json
//! {"format": "tactus.touch.v1", "units": "mm",
//!  "curves": [[[x, y, z], ...], [...], [...]],
//!  "contact": [x, y, z]}
//! ```
//! `contact` is optional; without it the crossing of the curves is estimated.

use std::path::{Path, PathBuf};

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// The format tag every touch file carries.
pub const TOUCH_FORMAT: &str = "tactus.touch.v1";

/// Fewest samples a curve may have: the parabola fit needs two on each side of the contact.
pub const MIN_POINTS_PER_CURVE: usize = 5;

/// Most samples a curve may have: the crossing search is quadratic in it, and a real tactile
/// sweep has hundreds, not millions.
pub const MAX_POINTS_PER_CURVE: usize = 10_000;
pub use crate::geometry::MAX_COORDINATE_MM;
/// The largest step between two consecutive samples of a curve, in median sample spacings of
/// the touch: a finger dragged across a surface samples it about evenly (the public benchmark's
/// touches stay within 1.6 spacings), and a step beyond this is a gap, a stray sample or two
/// drags in one curve, across which the curve fits would be wrong.
pub const MAX_STEP_SPACINGS: f64 = 10.0;

/// Curves of more samples than this find the crossing's nearest samples through a k-d tree
/// ([`Touch::crossing`]); the method's touches, of a few dozen, by a scan.
const DENSE_CROSSING: usize = 256;

/// Three data curves through one contact point, in the data (sensor) frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Touch {
    /// The three curves, each an ordered list of surface points.
    pub curves: [Vec<Point3<f64>>; 3],
    /// The contact point if the sensor reports it; otherwise the crossing is estimated.
    pub contact: Option<Point3<f64>>,
}

/// What can be wrong with a touch file.
#[derive(Debug, thiserror::Error)]
pub enum TouchError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// The JSON is malformed (truncated, a bare NaN, ...).
    #[error("{path}: not valid JSON: {message}")]
    Json { path: PathBuf, message: String },
    /// A field is missing or has the wrong shape.
    #[error("{path}: {message}")]
    Shape { path: PathBuf, message: String },
    /// Not three curves.
    #[error("{path}: a touch has exactly 3 curves, this one has {found}")]
    CurveCount { path: PathBuf, found: usize },
    /// A curve too short to fit.
    #[error("{path}: curve {curve} has {found} points; at least {MIN_POINTS_PER_CURVE} are needed for the fits")]
    TooFewPoints { path: PathBuf, curve: usize, found: usize },
    /// A curve too long to be a touch (bounds the work a file can cause).
    #[error("{path}: curve {curve} has more than {MAX_POINTS_PER_CURVE} points; a touch curve is at most {MAX_POINTS_PER_CURVE} samples")]
    TooManyPoints { path: PathBuf, curve: usize },
    /// NaN or infinity.
    #[error("{path}: curve {curve}, point {point}: coordinate {coord} is not a finite number")]
    NonFinite { path: PathBuf, curve: usize, point: usize, coord: usize },
    /// A coordinate too large to be one of a touch in millimetres.
    #[error(
        "{path}: curve {curve}, point {point}: coordinate {coord} is {value:e} mm, beyond ±{MAX_COORDINATE_MM:e} mm (a kilometre): not a touch in millimetres"
    )]
    OutOfRange { path: PathBuf, curve: usize, point: usize, coord: usize, value: f64 },
    /// Every sample of a curve is the same point.
    #[error("{path}: curve {curve}: all its {len} samples are the same point, so it has no direction to fit")]
    NoExtent { path: PathBuf, curve: usize, len: usize },
    /// Two consecutive samples much farther apart than the touch's sample spacing.
    #[error(
        "{path}: curve {curve}, points {point} to {next}: a step of {step_mm:.3} mm, {ratio:.0} times the touch's median sample spacing of {spacing_mm:.4} mm (at most {MAX_STEP_SPACINGS}): a gap, a stray sample or two drags in one curve",
        next = point + 1
    )]
    Jump { path: PathBuf, curve: usize, point: usize, step_mm: f64, spacing_mm: f64, ratio: f64 },
    /// The curves do not pass through one point.
    #[error(
        "{path}: the curves do not cross: their closest samples are {distance_mm:.3} mm apart (allowed {tolerance_mm:.3} mm, 3 sample spacings)"
    )]
    NotCrossing { path: PathBuf, distance_mm: f64, tolerance_mm: f64 },
    /// The contact lies too close to a curve's end for a two-sided fit.
    #[error("{path}: the contact is at point {index} of curve {curve}, which has {len} points; it needs 2 samples on each side")]
    ContactAtEnd { path: PathBuf, curve: usize, index: usize, len: usize },
    /// The given contact is far from the curves.
    #[error("{path}: `contact` is {distance_mm:.3} mm from curve {curve}, allowed {tolerance_mm:.3} mm")]
    ContactOffCurve { path: PathBuf, curve: usize, distance_mm: f64, tolerance_mm: f64 },
    /// A CSV line that is not `x,y,z`.
    #[error("{path}: line {line}: {message}")]
    Csv { path: PathBuf, line: usize, message: String },
}

#[derive(Serialize)]
struct TouchFileOut<'a> {
    format: &'a str,
    units: &'a str,
    curves: Vec<Vec<[f64; 3]>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    contact: Option<[f64; 3]>,
}

/// How close two touches' samples must all be for one touch to repeat the other
/// ([`Touch::repeats`]), mm: a micrometre, far below any tactile sensor's noise.
pub const REPEATED_SAMPLE_MM: f64 = 1e-3;

impl Touch {
    /// Whether one of the two touches repeats the other's samples: every sample of the one with
    /// fewer lies within [`REPEATED_SAMPLE_MM`] of one of the other's, in any order (the same
    /// file twice, or a copy with its curves reordered or reversed, or moved by a hair). Touches
    /// of one object are each new evidence to the joint recognition, and three copies of one
    /// touch raised a wrong answer's confidence from 0.83 to 0.97; a real second contact at the
    /// same place samples other points, with other noise.
    pub fn repeats(&self, other: &Touch) -> bool {
        let (a, b): (Vec<&Point3<f64>>, Vec<&Point3<f64>>) =
            (self.curves.iter().flatten().collect(), other.curves.iter().flatten().collect());
        let (few, many) = if a.len() <= b.len() { (a, b) } else { (b, a) };
        !few.is_empty() && few.iter().all(|p| many.iter().any(|q| (*p - *q).norm() <= REPEATED_SAMPLE_MM))
    }

    /// Reads and validates a touch file.
    pub fn read(path: &Path) -> Result<Touch, TouchError> {
        let text = crate::io::read_text_capped(path, crate::io::MAX_TOUCH_FILE_BYTES, "touch file")
            .map_err(|source| TouchError::Io { path: path.to_owned(), source })?;
        Touch::parse(path, &text)
    }

    /// Parses and validates the text of a touch file; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Touch, TouchError> {
        let p = || path.to_owned();
        // A byte-order mark, as some editors and exporters write, is not part of the JSON.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| TouchError::Json { path: p(), message: e.to_string() })?;
        // A key given twice in one object (two `contact`s) would be read as its last value.
        serde_json::from_str::<NoRepeatedKeys>(text).map_err(|e| TouchError::Shape { path: p(), message: e.to_string() })?;
        let shape = |message: String| TouchError::Shape { path: p(), message };
        let obj = value.as_object().ok_or_else(|| shape("the top level must be a JSON object".into()))?;
        match obj.get("format").and_then(|f| f.as_str()) {
            Some(TOUCH_FORMAT) => {}
            Some(other) => return Err(shape(format!("format is `{other}`, expected `{TOUCH_FORMAT}`"))),
            None => return Err(shape(format!("missing `format` (expected `{TOUCH_FORMAT}`)"))),
        }
        match obj.get("units") {
            None => {}
            Some(serde_json::Value::String(u)) if u == "mm" => {}
            Some(serde_json::Value::String(other)) => return Err(shape(format!("units are `{other}`; only `mm` is supported"))),
            Some(other) => return Err(shape(format!("`units` must be the string \"mm\" (or left out), got {other}"))),
        }
        let curves_v = obj.get("curves").ok_or_else(|| shape("missing `curves`".into()))?;
        let curves_a = curves_v.as_array().ok_or_else(|| shape("`curves` must be an array of 3 curves".into()))?;
        if curves_a.len() != 3 {
            return Err(TouchError::CurveCount { path: p(), found: curves_a.len() });
        }
        let mut curves: [Vec<Point3<f64>>; 3] = Default::default();
        for (ci, cv) in curves_a.iter().enumerate() {
            let pts = cv.as_array().ok_or_else(|| shape(format!("curve {ci} must be an array of [x, y, z] points")))?;
            if pts.len() > MAX_POINTS_PER_CURVE {
                return Err(TouchError::TooManyPoints { path: p(), curve: ci });
            }
            for (pi, pv) in pts.iter().enumerate() {
                curves[ci].push(parse_point(pv).map_err(|coord| match coord {
                    Some(coord) => TouchError::NonFinite { path: p(), curve: ci, point: pi, coord },
                    None => shape(format!("curve {ci}, point {pi}: must be [x, y, z]")),
                })?);
            }
        }
        let contact = match obj.get("contact") {
            None | Some(serde_json::Value::Null) => None,
            Some(cv) => Some(parse_point(cv).map_err(|_| shape("`contact` must be [x, y, z] with finite numbers".into()))?),
        };
        let touch = Touch { curves, contact };
        touch.validate(path)?;
        Ok(touch)
    }

    /// Checks what the estimator relies on: point counts, a real crossing, room on both sides.
    pub fn validate(&self, path: &Path) -> Result<(), TouchError> {
        for (ci, c) in self.curves.iter().enumerate() {
            if c.len() < MIN_POINTS_PER_CURVE {
                return Err(TouchError::TooFewPoints { path: path.to_owned(), curve: ci, found: c.len() });
            }
            if c.len() > MAX_POINTS_PER_CURVE {
                return Err(TouchError::TooManyPoints { path: path.to_owned(), curve: ci });
            }
            for (pi, q) in c.iter().enumerate() {
                if let Some(coord) = (0..3).find(|&k| !q[k].is_finite()) {
                    return Err(TouchError::NonFinite { path: path.to_owned(), curve: ci, point: pi, coord });
                }
                if let Some(coord) = (0..3).find(|&k| q[k].abs() > MAX_COORDINATE_MM) {
                    return Err(TouchError::OutOfRange { path: path.to_owned(), curve: ci, point: pi, coord, value: q[coord] });
                }
            }
        }
        if let Some((ci, c)) = self.curves.iter().enumerate().find(|(_, c)| c.iter().all(|p| *p == c[0])) {
            return Err(TouchError::NoExtent { path: path.to_owned(), curve: ci, len: c.len() });
        }
        let spacing = self.median_spacing();
        if spacing > 0.0 {
            for (ci, c) in self.curves.iter().enumerate() {
                if let Some((pi, step)) =
                    c.windows(2).map(|w| (w[1] - w[0]).norm()).enumerate().find(|&(_, d)| d > MAX_STEP_SPACINGS * spacing)
                {
                    return Err(TouchError::Jump {
                        path: path.to_owned(),
                        curve: ci,
                        point: pi,
                        step_mm: step,
                        spacing_mm: spacing,
                        ratio: step / spacing,
                    });
                }
            }
        }
        let tolerance = 3.0 * spacing;
        let crossing = self.crossing();
        if crossing.spread > tolerance {
            return Err(TouchError::NotCrossing { path: path.to_owned(), distance_mm: crossing.spread, tolerance_mm: tolerance });
        }
        if let Some(c) = self.contact {
            for (ci, curve) in self.curves.iter().enumerate() {
                let d = curve.iter().map(|q| (q - c).norm()).fold(f64::INFINITY, f64::min);
                if d > tolerance {
                    return Err(TouchError::ContactOffCurve { path: path.to_owned(), curve: ci, distance_mm: d, tolerance_mm: tolerance });
                }
            }
        }
        // The contact's samples, from the crossing found above (a second search is quadratic
        // too where the curves are long and the file gives no contact).
        let contact = self.contact.unwrap_or(crossing.point);
        let indices: [usize; 3] = std::array::from_fn(|ci| nearest_sample(&self.curves[ci], &contact));
        for (ci, &index) in indices.iter().enumerate() {
            let len = self.curves[ci].len();
            if index < 2 || index + 2 >= len {
                return Err(TouchError::ContactAtEnd { path: path.to_owned(), curve: ci, index, len });
            }
        }
        Ok(())
    }

    /// Median distance between consecutive samples over all curves, leaving out repeated
    /// samples (a sensor read faster than it moves repeats its last reading, and a median of
    /// zero would leave the crossing no tolerance).
    pub fn median_spacing(&self) -> f64 {
        median_step(self.curves.iter().flat_map(|c| c.windows(2)))
    }

    /// The estimated crossing: for each sample of curve 0, the nearest samples of curves 1 and
    /// 2; the triple of least spread.
    pub fn crossing(&self) -> Crossing {
        self.crossing_with(DENSE_CROSSING)
    }

    /// [`Touch::crossing`], the nearest samples of a curve of more than `dense` samples found
    /// through a k-d tree instead of a scan of the curve (the same sample: every one within a
    /// hair of the tree's nearest is compared as the scan compares them, ties to the lower
    /// index), so that the search is not quadratic in the samples.
    fn crossing_with(&self, dense: usize) -> Crossing {
        let trees = [1, 2].map(|ci| {
            let curve = &self.curves[ci];
            (curve.len() > dense)
                .then(|| ImmutableKdTree::<f64, 3>::new_from_slice(&curve.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>()).ok())
                .flatten()
        });
        let nearest = |ci: usize, q: &Point3<f64>| -> (usize, f64) {
            let curve = &self.curves[ci];
            let by_distance = |a: &(usize, f64), b: &(usize, f64)| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0));
            let scan = || curve.iter().enumerate().map(|(i, r)| (i, (r - q).norm())).min_by(by_distance);
            let found = match &trees[ci - 1] {
                Some(kd) => {
                    let at = [q.x, q.y, q.z];
                    let nn = kd.query(&at).nearest_one::<SquaredEuclidean<f64>>().execute();
                    let reach = nn.distance.max(0.0) * (1.0 + 1e-9) + 1e-300;
                    let near = kd.query(&at).within::<SquaredEuclidean<f64>>(reach).execute();
                    near.into_iter().map(|n| n.item as usize).map(|i| (i, (curve[i] - q).norm())).min_by(by_distance).or_else(scan)
                }
                None => scan(),
            };
            found.unwrap_or((0, f64::INFINITY))
        };
        let mut best = Crossing { indices: [0; 3], point: Point3::origin(), spread: f64::INFINITY };
        for (i0, q0) in self.curves[0].iter().enumerate() {
            let (i1, d1) = nearest(1, q0);
            if d1 >= best.spread {
                // The spread is at least d1: this sample cannot be the crossing.
                continue;
            }
            let (i2, d2) = nearest(2, q0);
            let (Some(q1), Some(q2)) = (self.curves[1].get(i1), self.curves[2].get(i2)) else { continue };
            let spread = d1.max(d2).max((q1 - q2).norm());
            if spread < best.spread {
                let point = Point3::from((q0.coords + q1.coords + q2.coords) / 3.0);
                best = Crossing { indices: [i0, i1, i2], point, spread };
            }
        }
        best
    }

    /// The contact point: as given by the file, otherwise the estimated crossing.
    pub fn contact_point(&self) -> Point3<f64> {
        self.contact.unwrap_or_else(|| self.crossing().point)
    }

    /// Per curve, the index of the sample nearest the contact point.
    pub fn contact_indices(&self) -> [usize; 3] {
        let c = self.contact_point();
        std::array::from_fn(|ci| nearest_sample(&self.curves[ci], &c))
    }

    /// Total number of samples.
    pub fn n_points(&self) -> usize {
        self.curves.iter().map(Vec::len).sum()
    }

    /// The touch averaged down towards `to_per_curve` samples per curve when one of its curves
    /// has more than `max_per_curve` (ours): a sensor read at a high rate gives thousands of
    /// samples, the method's touches a few dozen, its fit window is counted in samples, and a
    /// registration's cost grows with them. Each curve of more than `to_per_curve` keeps every
    /// `k`-th sample counted from the contact's, `k` the smallest odd stride that leaves at most
    /// `to_per_curve`, but never more than makes the kept samples `max_spacing_mm` apart (the
    /// fit window stays a few millimetres on a long curve, which keeps more samples; `0`: no
    /// bound), each replaced by the mean of the `k` samples
    /// centred on it (fewer at a curve's ends): a box filter before the decimation, so the
    /// noise falls by about `√k` instead of being thrown away with the samples. A mean of a
    /// window of half-length `w` lies `κ w² / 6` inside a curve of curvature `κ`: with 24 mm
    /// curves averaged to 21 samples, `w` is 0.6 mm and the offset 0.006 mm at `κ` = 0.1 mm⁻¹
    /// (a local quadratic instead, which has none, was tried and answered worse: EXPERIMENTS.md).
    /// A curve's stride never exceeds half its samples on either side of the contact, so that
    /// each side keeps two. The contact stays the dense touch's point
    /// ([`Touch::contact_point`]). Returns the touch and the largest stride, the samples each
    /// point stands for; `1`, and the touch itself, when no curve is over the limit or the
    /// limit is 0.
    pub fn coarsened(&self, max_per_curve: usize, to_per_curve: usize, max_spacing_mm: f64) -> (std::borrow::Cow<'_, Touch>, usize) {
        let longest = self.curves.iter().map(Vec::len).max().unwrap_or(0);
        if max_per_curve < MIN_POINTS_PER_CURVE || longest <= max_per_curve {
            return (std::borrow::Cow::Borrowed(self), 1);
        }
        let to = to_per_curve.clamp(MIN_POINTS_PER_CURVE, max_per_curve);
        // The crossing is quadratic in the samples: found once.
        let contact = self.contact_point();
        let strides: [(usize, usize); 3] = std::array::from_fn(|ci| {
            let (n, c) = (self.curves[ci].len(), nearest_sample(&self.curves[ci], &contact));
            // An odd `k` leaves at most ⌊(n − 1) / k⌋ + 1 samples of a curve of `n`.
            let wanted = (n.saturating_sub(1)).div_ceil(to - 1).max(1);
            let mut k = wanted | 1;
            // Never sparser than `max_spacing_mm`: a long curve keeps more samples. The spacing
            // is read over `wanted` samples at a time, where the noise, which can be far larger
            // than one step of a dense curve, is a small part of the distance.
            let step = median_step(self.curves[ci].windows(wanted + 1).map(|w| [w[0], w[wanted]])) / wanted as f64;
            let room = if step > 0.0 && max_spacing_mm > 0.0 { (max_spacing_mm / step).floor().min(n as f64) as usize } else { n };
            let room = room.min(c / 2).min(n.saturating_sub(c + 1) / 2);
            if k > room {
                k = room.saturating_sub(1) | 1;
            }
            (k, c)
        });
        let widest = strides.iter().map(|&(k, _)| k).max().unwrap_or(1);
        if widest <= 1 {
            return (std::borrow::Cow::Borrowed(self), 1);
        }
        let curves = std::array::from_fn(|ci| {
            let (curve, (k, c)) = (&self.curves[ci], strides[ci]);
            if k <= 1 {
                return curve.clone();
            }
            (c % k..curve.len()).step_by(k).map(|i| window_mean(curve, i, k / 2)).collect()
        });
        (std::borrow::Cow::Owned(Touch { curves, contact: Some(contact) }), widest)
    }

    /// The touch moved rigidly: every point `p` becomes `rotation · p + translation`.
    pub fn transformed(&self, rotation: &Matrix3<f64>, translation: &Vector3<f64>) -> Touch {
        let f = |p: &Point3<f64>| Point3::from(rotation * p.coords + translation);
        Touch { curves: self.curves.clone().map(|c| c.iter().map(f).collect()), contact: self.contact.as_ref().map(f) }
    }

    /// Serializes to the `tactus.touch.v1` JSON text.
    pub fn to_json(&self) -> String {
        let out = TouchFileOut {
            format: TOUCH_FORMAT,
            units: "mm",
            curves: self.curves.iter().map(|c| c.iter().map(|p| [p.x, p.y, p.z]).collect()).collect(),
            contact: self.contact.map(|p| [p.x, p.y, p.z]),
        };
        serde_json::to_string(&out).unwrap_or_default()
    }

    /// Writes the touch file atomically.
    pub fn write(&self, path: &Path) -> Result<(), TouchError> {
        crate::io::write_atomic(path, self.to_json().as_bytes()).map_err(|source| TouchError::Io { path: path.to_owned(), source })
    }

    /// Builds a touch from three text files of `x,y,z` lines (commas, semicolons, tabs or spaces;
    /// `#` comments and one header line allowed), as robot logs usually come.
    pub fn from_csv(paths: &[PathBuf; 3]) -> Result<Touch, TouchError> {
        let mut texts: [String; 3] = Default::default();
        for (text, path) in texts.iter_mut().zip(paths) {
            *text = crate::io::read_text_capped(path, crate::io::MAX_CSV_FILE_BYTES, "CSV curve file")
                .map_err(|source| TouchError::Io { path: path.clone(), source })?;
        }
        Touch::from_csv_texts(paths, &texts)
    }

    /// [`Touch::from_csv`] on texts already read; `paths` name them in errors.
    pub fn from_csv_texts(paths: &[PathBuf; 3], texts: &[String; 3]) -> Result<Touch, TouchError> {
        let mut curves: [Vec<Point3<f64>>; 3] = Default::default();
        // Each point's line in its file, for the curves' checks to name.
        let mut lines: [Vec<usize>; 3] = Default::default();
        for (ci, (path, text)) in paths.iter().zip(texts).enumerate() {
            for (li, line) in text.lines().enumerate() {
                let line = line.split('#').next().unwrap_or("").trim();
                if line.is_empty() {
                    continue;
                }
                // Spreadsheets quote their fields: `"1","2","3"` is the row 1,2,3.
                let fields: Vec<&str> = line
                    .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
                    .map(|s| s.trim_matches('"'))
                    .filter(|s| !s.is_empty())
                    .collect();
                let nums: Result<Vec<f64>, _> = fields.iter().map(|s| s.parse::<f64>()).collect();
                match nums {
                    Ok(v) if v.len() == 3 => {
                        if v.iter().any(|x| !x.is_finite()) {
                            return Err(TouchError::Csv { path: path.clone(), line: li + 1, message: "coordinates must be finite".into() });
                        }
                        if curves[ci].len() == MAX_POINTS_PER_CURVE {
                            return Err(TouchError::TooManyPoints { path: path.clone(), curve: ci });
                        }
                        curves[ci].push(Point3::new(v[0], v[1], v[2]));
                        lines[ci].push(li + 1);
                    }
                    Ok(v) => {
                        return Err(TouchError::Csv {
                            path: path.clone(),
                            line: li + 1,
                            message: format!("expected 3 numbers x,y,z, found {}", v.len()),
                        });
                    }
                    Err(_) if curves[ci].is_empty() && li == 0 => {} // a header line
                    Err(e) => return Err(TouchError::Csv { path: path.clone(), line: li + 1, message: format!("not a number: {e}") }),
                }
            }
        }
        let touch = Touch { curves, contact: None };
        touch.validate(&paths[0]).map_err(|e| located_in_csv(e, paths, &lines))?;
        Ok(touch)
    }
}

/// A check of one curve of a touch read from three CSV files ([`Touch::from_csv_texts`]), said
/// of that curve's file and, where it is about a sample, of its line: the checks name the first
/// file, as a touch file is one.
fn located_in_csv(e: TouchError, paths: &[PathBuf; 3], lines: &[Vec<usize>; 3]) -> TouchError {
    let (curve, point) = match &e {
        TouchError::Jump { curve, point, .. } => (*curve, Some(*point + 1)),
        TouchError::NonFinite { curve, point, .. } | TouchError::OutOfRange { curve, point, .. } => (*curve, Some(*point)),
        TouchError::TooFewPoints { curve, .. } | TouchError::NoExtent { curve, .. } | TouchError::ContactAtEnd { curve, .. } => {
            (*curve, None)
        }
        _ => return e,
    };
    let Some(path) = paths.get(curve) else { return e };
    let text = e.to_string();
    let message = text.strip_prefix(&format!("{}: ", paths[0].display())).unwrap_or(&text).to_string();
    match point.and_then(|p| lines.get(curve)?.get(p)) {
        Some(&line) => TouchError::Csv { path: path.clone(), line, message },
        None => TouchError::Shape { path: path.clone(), message },
    }
}

/// Where the three curves cross.
#[derive(Clone, Copy, Debug)]
pub struct Crossing {
    /// Per curve, the sample index at the crossing.
    pub indices: [usize; 3],
    /// The mean of those three samples.
    pub point: Point3<f64>,
    /// The largest distance between the three samples, mm.
    pub spread: f64,
}

/// `Err(Some(k))` for a non-finite coordinate `k`, `Err(None)` for a wrong shape.
fn parse_point(v: &serde_json::Value) -> Result<Point3<f64>, Option<usize>> {
    let a = v.as_array().ok_or(None)?;
    if a.len() != 3 {
        return Err(None);
    }
    let mut xyz = [0.0; 3];
    for (k, c) in a.iter().enumerate() {
        let x = c.as_f64().ok_or(Some(k))?;
        if !x.is_finite() {
            return Err(Some(k));
        }
        xyz[k] = x;
    }
    Ok(Point3::new(xyz[0], xyz[1], xyz[2]))
}

/// Ground truth of a simulated touch, in the same form as the public benchmark's truth files:
/// `data = rotation · model + translation`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Truth {
    /// The model's name.
    pub model: String,
    /// The contact point in model coordinates.
    pub contact_model: [f64; 3],
    /// The outward normal at the contact, model coordinates.
    #[serde(default)]
    pub normal_model: Option<[f64; 3]>,
    /// Rotation of the motion model → data (row-major 3 × 3).
    pub rotation: [[f64; 3]; 3],
    /// Translation of the motion model → data.
    pub translation: [f64; 3],
    /// The seed the touch was simulated with.
    #[serde(default)]
    pub seed: u64,
}

/// Whether a truth's pose and true points are a pose and places: every number finite, the
/// translation and the points within [`MAX_COORDINATE_MM`], and the rotation (row-major) a
/// rotation, orthonormal to 1e-3 as one written with six decimals is and of determinant +1 (no
/// scaling, no mirror). Else why not. Truth files, set truths and sessions share it.
pub fn check_pose(rotation: &[[f64; 3]; 3], translation: &[f64; 3], points: &[[f64; 3]]) -> Result<(), String> {
    let coordinates = || translation.iter().chain(points.iter().flatten());
    if rotation.iter().flatten().chain(coordinates()).any(|x| !x.is_finite()) {
        return Err("a number that is not finite".into());
    }
    if let Some(x) = coordinates().find(|x| x.abs() > MAX_COORDINATE_MM) {
        return Err(format!("a coordinate of {x:e} mm, beyond ±{MAX_COORDINATE_MM:e} mm"));
    }
    let r = Matrix3::from_row_slice(&rotation.concat());
    let off = (r * r.transpose() - Matrix3::identity()).norm();
    if off > 1e-3 {
        return Err(format!("`rotation` is not a rotation: R Rᵀ is {off:.3e} from the identity"));
    }
    if r.determinant() < 0.0 {
        return Err("`rotation` is a reflection (determinant −1), not a rotation".into());
    }
    Ok(())
}

impl Truth {
    /// Reads a truth file.
    pub fn read(path: &Path) -> Result<Truth, TouchError> {
        let text = crate::io::read_text_capped(path, crate::io::MAX_TRUTH_FILE_BYTES, "truth file")
            .map_err(|source| TouchError::Io { path: path.to_owned(), source })?;
        let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
        let truth: Truth = serde_json::from_str(text).map_err(|e| TouchError::Json { path: path.to_owned(), message: e.to_string() })?;
        truth.check().map_err(|message| TouchError::Shape { path: path.to_owned(), message })?;
        Ok(truth)
    }

    /// Whether the truth is a pose and a place ([`check_pose`], with the contact), and its
    /// normal, if given, finite and of unit length (to 1e-3). Else what is wrong.
    pub fn check(&self) -> Result<(), String> {
        check_pose(&self.rotation, &self.translation, &[self.contact_model])?;
        if let Some(n) = self.normal_model {
            let len = nalgebra::Vector3::from(n).norm();
            if !len.is_finite() || (len - 1.0).abs() > 1e-3 {
                return Err(format!("`normal_model` has length {len}, not 1"));
            }
        }
        Ok(())
    }

    /// Writes it atomically.
    pub fn write(&self, path: &Path) -> Result<(), TouchError> {
        let text = serde_json::to_string_pretty(self).unwrap_or_default();
        crate::io::write_atomic(path, text.as_bytes()).map_err(|source| TouchError::Io { path: path.to_owned(), source })
    }

    /// The contact in model coordinates as a point.
    pub fn contact(&self) -> Point3<f64> {
        Point3::from(self.contact_model)
    }

    /// The pose the recognizer should find, data → model (the inverse of the truth's
    /// `data = R · model + t`).
    pub fn model_from_data(&self) -> nalgebra::Isometry3<f64> {
        let r = self.rotation_matrix();
        let t = nalgebra::Vector3::from(self.translation);
        let rot = nalgebra::UnitQuaternion::from_matrix(&r.transpose());
        nalgebra::Isometry3::from_parts(nalgebra::Translation3::from(-(r.transpose() * t)), rot)
    }

    /// The rotation as a matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2])
    }

    /// Where the truth file of a touch file lives: `NAME.json` → `NAME.truth.json` beside it, or
    /// in a sibling `truth/` folder as in the public benchmark.
    pub fn path_for(touch_path: &Path) -> Vec<PathBuf> {
        let stem = touch_path.file_stem().and_then(|s| s.to_str()).unwrap_or("touch");
        let dir = touch_path.parent().unwrap_or(Path::new("."));
        let mut out = vec![dir.join(format!("{stem}.truth.json"))];
        if let Some(up) = dir.parent() {
            out.push(up.join("truth").join(format!("{stem}.truth.json")));
        }
        out
    }
}

/// The median of the nonzero distances between the pairs of samples (0 for none).
fn median_step<P: AsRef<[Point3<f64>]>>(pairs: impl Iterator<Item = P>) -> f64 {
    let mut d: Vec<f64> = pairs.map(|w| (w.as_ref()[1] - w.as_ref()[0]).norm()).filter(|&d| d > 0.0).collect();
    if d.is_empty() {
        return 0.0;
    }
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

/// The index of the sample of `curve` nearest `c` (the first of equals; 0 for no sample).
fn nearest_sample(curve: &[Point3<f64>], c: &Point3<f64>) -> usize {
    curve.iter().enumerate().min_by(|a, b| (a.1 - c).norm().total_cmp(&(b.1 - c).norm())).map_or(0, |(i, _)| i)
}

/// The mean of the samples of `curve` within `h` of sample `i` (in index, clipped to the
/// curve).
fn window_mean(curve: &[Point3<f64>], i: usize, h: usize) -> Point3<f64> {
    let window = &curve[i.saturating_sub(h)..=(i + h).min(curve.len() - 1)];
    Point3::from(window.iter().map(|p| p.coords).sum::<Vector3<f64>>() / window.len() as f64)
}

/// Any JSON, refused when one of its objects gives a key twice (serde_json keeps the last).
struct NoRepeatedKeys;

impl<'de> serde::Deserialize<'de> for NoRepeatedKeys {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(NoRepeatedKeysVisitor)
    }
}

struct NoRepeatedKeysVisitor;

impl<'de> serde::de::Visitor<'de> for NoRepeatedKeysVisitor {
    type Value = NoRepeatedKeys;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<NoRepeatedKeys, E> {
        Ok(NoRepeatedKeys)
    }
    fn visit_i64<E>(self, _: i64) -> Result<NoRepeatedKeys, E> {
        Ok(NoRepeatedKeys)
    }
    fn visit_u64<E>(self, _: u64) -> Result<NoRepeatedKeys, E> {
        Ok(NoRepeatedKeys)
    }
    fn visit_f64<E>(self, _: f64) -> Result<NoRepeatedKeys, E> {
        Ok(NoRepeatedKeys)
    }
    fn visit_str<E>(self, _: &str) -> Result<NoRepeatedKeys, E> {
        Ok(NoRepeatedKeys)
    }
    fn visit_unit<E>(self) -> Result<NoRepeatedKeys, E> {
        Ok(NoRepeatedKeys)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<NoRepeatedKeys, A::Error> {
        while seq.next_element::<NoRepeatedKeys>()?.is_some() {}
        Ok(NoRepeatedKeys)
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<NoRepeatedKeys, A::Error> {
        let mut seen = std::collections::HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            if !seen.insert(key.clone()) {
                return Err(serde::de::Error::custom(format!("the key `{key}` is given twice in one object")));
            }
            map.next_value::<NoRepeatedKeys>()?;
        }
        Ok(NoRepeatedKeys)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three straight curves through the origin with `n` samples each at `h` mm, the contact
    /// at sample `c` of each, every sample's `z` its index (so each average is known).
    fn lines(n: usize, c: usize, h: f64) -> Touch {
        let curve = |angle: f64| {
            let d = Vector3::new(angle.cos(), angle.sin(), 0.0);
            (0..n).map(|i| Point3::from(d * (i as f64 - c as f64) * h + Vector3::z() * i as f64)).collect()
        };
        let third = std::f64::consts::FRAC_PI_3;
        Touch { curves: [curve(0.0), curve(third), curve(2.0 * third)], contact: None }
    }

    #[test]
    fn a_dense_touch_is_averaged_down_about_its_contact_and_a_sparse_one_kept() {
        let sparse = lines(61, 30, 1.2);
        let (same, k) = sparse.coarsened(61, 21, 0.0);
        assert!(matches!(same, std::borrow::Cow::Borrowed(_)) && k == 1, "within the limit: the touch itself");
        assert_eq!(lines(3001, 1500, 0.01).coarsened(0, 21, 0.0).1, 1, "a limit of 0 never averages");
        // 3,001 samples per curve at 0.01 mm, the contact in the middle, to 61: every 51st
        // sample (the smallest odd stride leaving 61), counted from the contact's, the mean of
        // the 51 around it (z is the index, so each mean is known).
        let dense = lines(3001, 1500, 0.01);
        let (touch, k) = dense.coarsened(61, 61, 0.0);
        assert_eq!(k, 51);
        for curve in &touch.curves {
            assert_eq!(curve.len(), 59);
            assert!((curve[0].z - 23.0).abs() < 1e-9, "the first keeps sample 1500 mod 51 = 21, the mean of 0..=46: {}", curve[0].z);
            assert!((curve[29].z - 1500.0).abs() < 1e-9 && curve[29].xy().coords.norm() < 1e-9);
            assert!(((curve[30] - curve[29]).xy().norm() - 0.51).abs() < 1e-9);
            assert!((curve[58].z - 2977.0).abs() < 1e-9, "the last, sample 2979, the mean of 2954..=3000");
        }
        assert_eq!(touch.contact, Some(dense.contact_point()), "the contact is the dense touch's");
        assert_eq!(touch.contact_indices(), [29; 3]);
        assert!(touch.validate(Path::new("t.json")).is_ok());
        // To 21: every 151st, 19 left.
        let (touch, k) = dense.coarsened(61, 21, 0.0);
        assert_eq!((k, touch.curves.iter().map(Vec::len).max()), (151, Some(19)));
        // An off-centre contact: the stride leaves two samples on its short side.
        let skewed = lines(3001, 7, 0.01);
        let (touch, k) = skewed.coarsened(61, 21, 0.0);
        assert_eq!(k, 3);
        assert_eq!(touch.contact_indices(), [2; 3]);
        assert!(touch.curves.iter().all(|c| c.len() == 1000));
        // A contact two samples from an end leaves nothing to average.
        assert_eq!(lines(3001, 2, 0.01).coarsened(61, 21, 0.0).1, 1);
        // Each curve has its own stride: only the dense one is averaged down.
        let mut mixed = lines(21, 10, 1.2);
        mixed.curves[0] = dense.curves[0].iter().map(|p| Point3::new(p.x, p.y, 10.0 + (p.z - 1500.0) / 150.0)).collect();
        let (touch, k) = mixed.coarsened(61, 21, 0.0);
        assert_eq!(k, 151);
        assert_eq!(touch.curves.iter().map(Vec::len).collect::<Vec<_>>(), [19, 21, 21]);
        assert_eq!(touch.curves[1], mixed.curves[1]);
        // The averaged samples never farther apart than the bound: a 120 mm curve of 9,999
        // samples at 0.012 mm keeps every 99th (1.19 mm), 101 samples, not 21 at 6 mm.
        let mut long = lines(9999, 4999, 0.012);
        for curve in &mut long.curves {
            for p in curve.iter_mut() {
                p.z *= 1e-9;
            }
        }
        let (touch, k) = long.coarsened(61, 21, 1.2);
        assert_eq!(k, 99);
        assert!(touch.curves.iter().all(|c| c.len() == 101), "{:?}", touch.curves.iter().map(Vec::len).collect::<Vec<_>>());
        assert_eq!(long.coarsened(61, 21, 0.0).1, 501, "unbounded: 21 samples");
    }

    /// Repeated samples (a sensor read faster than it moves) do not make the spacing zero, which
    /// would leave the crossing and the contact no tolerance.
    #[test]
    fn repeated_samples_leave_the_spacing_that_of_the_distinct_ones() {
        let mut t = lines(41, 20, 0.5);
        for curve in &mut t.curves {
            *curve = curve.iter().flat_map(|p| [*p; 3]).collect();
        }
        let spacing = lines(41, 20, 0.5).median_spacing();
        assert!(spacing > 0.0 && (t.median_spacing() - spacing).abs() < 1e-12);
        t.contact = Some(t.contact_point() + Vector3::new(0.0, 0.0, 1e-4));
        assert!(t.validate(Path::new("t.json")).is_ok(), "{:?}", t.validate(Path::new("t.json")));
        // A curve that is one point repeated is refused as such.
        let p = t.curves[1][0];
        t.curves[1] = vec![p; 9];
        let e = t.validate(Path::new("t.json")).unwrap_err().to_string();
        assert_eq!(e, "t.json: curve 1: all its 9 samples are the same point, so it has no direction to fit");
    }

    /// The crossing of a dense touch through k-d trees is the scan's, sample for sample, ties
    /// included.
    #[test]
    fn the_crossing_through_trees_is_the_scans() {
        let dense = lines(3001, 1500, 0.01);
        assert_eq!(dense.crossing_with(256).indices, dense.crossing_with(usize::MAX).indices);
        assert_eq!(dense.crossing_with(256).indices, [1500; 3]);
        // Noisy, off-centre, of different lengths, and with samples repeated (exact ties).
        let mut rng = 17u64;
        let mut noise = || {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (rng >> 11) as f64 / (1u64 << 53) as f64 * 0.2 - 0.1
        };
        let mut t = lines(2001, 700, 0.012);
        for curve in &mut t.curves {
            for p in curve.iter_mut() {
                *p += Vector3::new(noise(), noise(), noise());
            }
        }
        t.curves[1].truncate(1500);
        let twin = t.curves[2][900];
        t.curves[2].insert(901, twin);
        for (dense, scan) in [(t.crossing_with(256), t.crossing_with(usize::MAX)), (t.crossing_with(0), t.crossing_with(usize::MAX))] {
            assert_eq!(dense.indices, scan.indices);
            assert_eq!(dense.spread.to_bits(), scan.spread.to_bits());
        }
    }

    /// On a curve that bends, an averaged point lies `κ w² / 6` inside it (the offset the docs
    /// state), `w` the window's half-length.
    #[test]
    fn an_averaged_down_curve_lies_inside_by_the_box_filters_offset() {
        let radius = 10.0;
        let (n, c, h) = (2001, 1000, 0.012);
        let tilted = |t: f64| -> Vec<Point3<f64>> {
            (0..n)
                .map(|i| (i as f64 - c as f64) * h / radius)
                .map(|a| Point3::new(radius * a.sin() * t.cos(), radius * a.sin() * t.sin(), radius * a.cos()))
                .collect()
        };
        let third = std::f64::consts::FRAC_PI_3;
        let touch = Touch { curves: [tilted(0.0), tilted(third), tilted(2.0 * third)], contact: None };
        let (coarse, k) = touch.coarsened(61, 21, 1.2);
        assert_eq!(k, 99, "1.2 mm over 0.012 mm, odd");
        // Whole windows: the mean of s² over 99 samples at h is h² · 49 · 50 / 3, halved by the
        // radius, the continuous κ w² / 6 to within 2%.
        let expected = h * h * 49.0 * 50.0 / 3.0 / (2.0 * radius);
        let w = 49.5 * h;
        assert!((expected - w * w / (6.0 * radius)).abs() < 0.02 * expected);
        let inside = radius - coarse.curves[0][coarse.contact_indices()[0]].coords.norm();
        assert!((inside - expected).abs() < 1e-3 * expected, "{inside} mm inside, expected {expected}");
    }

    /// A truth is a pose and a place: each way it can fail is named.
    #[test]
    fn a_truth_checks_its_pose_its_contact_and_its_normal() {
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let good = Truth {
            model: "m".into(),
            contact_model: [1.0, 2.0, 3.0],
            normal_model: Some([0.0, 0.6, 0.8]),
            rotation: [[c, -c, 0.0], [c, c, 0.0], [0.0, 0.0, 1.0]],
            translation: [10.0, 0.0, -5.0],
            seed: 0,
        };
        assert_eq!(good.check(), Ok(()));
        // Six decimals, as files write them, still read as a rotation.
        let r = (c * 1e6).round() / 1e6;
        let rounded = Truth { rotation: [[r, -r, 0.0], [r, r, 0.0], [0.0, 0.0, 1.0]], ..good.clone() };
        assert_eq!(rounded.check(), Ok(()));
        let bad = |t: Truth| t.check().unwrap_err();
        assert_eq!(bad(Truth { translation: [f64::NAN, 0.0, 0.0], ..good.clone() }), "a number that is not finite");
        assert_eq!(bad(Truth { contact_model: [0.0, 2e6, 0.0], ..good.clone() }), "a coordinate of 2e6 mm, beyond ±1e6 mm");
        assert!(
            bad(Truth { rotation: [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]], ..good.clone() })
                .starts_with("`rotation` is not a rotation")
        );
        assert_eq!(
            bad(Truth { rotation: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], ..good.clone() }),
            "`rotation` is a reflection (determinant −1), not a rotation"
        );
        assert_eq!(bad(Truth { normal_model: Some([0.0, 0.0, 2.0]), ..good.clone() }), "`normal_model` has length 2, not 1");
        assert_eq!(bad(Truth { normal_model: Some([f64::NAN, 0.0, 1.0]), ..good.clone() }), "`normal_model` has length NaN, not 1");
        assert_eq!(Truth { normal_model: None, ..good }.check(), Ok(()));
    }
}
