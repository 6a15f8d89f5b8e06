//! What a search did, step by step, as plain data: the lookup's candidates, every local-search
//! step with its rotation profile, the final registration, and what it cost. The workbench plays
//! a trace back and the Rerun logger writes it; nothing here knows who is watching.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

/// A place on a model: parameters of a closed form, or a mesh vertex.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Site {
    /// Parameters `(u, v)` of a closed-form surface.
    Uv { u: f64, v: f64 },
    /// A mesh vertex index.
    Vertex(u32),
}

/// A table entry that passed the lookup.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Index of the entry in the model's lookup table.
    pub entry: usize,
    /// Where it is.
    pub site: Site,
    /// Its point, model frame.
    pub point_model: Point3<f64>,
    /// The table's `(k1, k2)` there.
    pub k1: f64,
    /// See `k1`.
    pub k2: f64,
    /// `max(|Δk1|, |Δk2|)` to the touch's estimate, mm⁻¹.
    pub curvature_distance: f64,
    /// Which estimate placed it (an index into `Recognition::estimates`): `0` for the
    /// estimate's own normal orientation, `1` for the flipped one; `2` and `3` the same on the
    /// touch's patch normal (the last-resort scan).
    pub side: u8,
}

impl Candidate {
    /// The same candidate, bit for bit (a NaN equals itself here, unlike `==`): whether a
    /// lookup run again gave back what an earlier one did.
    pub fn same_as(&self, o: &Candidate) -> bool {
        let site = match (self.site, o.site) {
            (Site::Uv { u, v }, Site::Uv { u: ou, v: ov }) => u.to_bits() == ou.to_bits() && v.to_bits() == ov.to_bits(),
            (Site::Vertex(a), Site::Vertex(b)) => a == b,
            _ => false,
        };
        let bits = |c: &Candidate| [c.point_model.x, c.point_model.y, c.point_model.z, c.k1, c.k2, c.curvature_distance].map(f64::to_bits);
        site && self.entry == o.entry && self.side == o.side && bits(self) == bits(o)
    }
}

/// What moved the search to a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum StepKind {
    /// The candidate itself, after the full rotation search.
    Start,
    /// A move of the local search (gradient step or better neighbour).
    Descent,
    /// The final rigid refinement (ours, not the method's).
    Refine,
    /// The same pose measured again by the closest point on a closed form's domain (ours: the
    /// Taylor distance the search used is to the whole implicit surface).
    Measured,
}

/// One step of a local search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchStep {
    /// Why this step exists.
    pub kind: StepKind,
    /// Where the contact sits on the model.
    pub site: Site,
    /// The contact's position, model frame.
    pub point_model: Point3<f64>,
    /// Rotation about the model normal, radians, relative to the site's reference tangent.
    pub theta: f64,
    /// Superposition error `ε`, mm (∞ where no placement had one: `null` in JSON).
    #[serde(with = "crate::io::infinite_as_null")]
    pub error: f64,
    /// The pose placing the data on the model at this step.
    pub model_from_data: Isometry3<f64>,
    /// `(θ, ε)` samples of the rotation search at this step (full sweep at the start, the
    /// local bracket afterwards; an `ε` of ∞ is `null` in JSON).
    #[serde(with = "crate::io::infinite_as_null_pairs")]
    pub theta_profile: Vec<(f64, f64)>,
    /// Distance queries spent up to and including this step.
    pub evaluations: u64,
}

/// A finished registration of a touch onto one model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Registration {
    /// Registration error, mm (mean distance of the registered data points to the model; ∞
    /// where no placement had one, `null` in JSON): the last step's. On a closed form searched
    /// with the Taylor distance, the registrations that could be the model's best are measured
    /// again by the numerical closest point on its domain, a last step of
    /// [`StepKind::Measured`], and this is that distance.
    #[serde(with = "crate::io::infinite_as_null")]
    pub error: f64,
    /// Estimated contact point, model frame.
    pub contact_model: Point3<f64>,
    /// Pose mapping data coordinates to model coordinates.
    pub model_from_data: Isometry3<f64>,
    /// The site the local search ended at.
    pub site: Site,
}

/// One local search from one candidate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchTrace {
    /// Rank of the candidate in the lookup (0 = closest curvature).
    pub candidate_rank: usize,
    /// The candidate it started from.
    pub candidate: Candidate,
    /// Every step, in order; the last is the local minimum.
    pub steps: Vec<SearchStep>,
    /// The result.
    pub registration: Registration,
    /// Whether it was stopped before converging (cancelled or out of steps).
    pub interrupted: bool,
    /// Whether it started from its candidate's best screened pose (only the rigid refinement
    /// moved it) rather than from a rotation search at the candidate's site.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub from_screened: bool,
    /// Whether its candidate was searched both ways, from the screened pose and from the site,
    /// both searches kept, the one from the site right after the other (a model in contention,
    /// [`crate::recognition::ScreenParams::contention`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub contended: bool,
}

impl SearchTrace {
    /// Distance queries spent by the whole search.
    pub fn evaluations(&self) -> u64 {
        self.steps.last().map_or(0, |s| s.evaluations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_candidate_is_the_same_as_its_copy_even_with_a_nan_and_differs_in_any_bit() {
        let c = Candidate {
            entry: 7,
            site: Site::Uv { u: 0.5, v: f64::NAN },
            point_model: Point3::new(1.0, 2.0, 3.0),
            k1: f64::NAN,
            k2: -0.0,
            curvature_distance: 0.01,
            side: 1,
        };
        let copy = c;
        assert!(c.same_as(&copy) && c != copy, "`==` says a NaN differs, same_as does not");
        let zero = Candidate { k2: 0.0, ..c };
        assert!(!c.same_as(&zero), "-0 and +0 are other bits");
        assert!(!c.same_as(&Candidate { side: 0, ..c }));
        assert!(!c.same_as(&Candidate { entry: 8, ..c }));
        assert!(!c.same_as(&Candidate { site: Site::Vertex(7), ..c }));
        let v = Candidate { site: Site::Vertex(3), k1: 0.2, ..c };
        assert!(v.same_as(&v) && !v.same_as(&Candidate { site: Site::Vertex(4), ..v }));
    }

    /// A search with no finite error (a closed form whose closest point was not found, a
    /// rotation whose sum stopped at its bound) is written with `null` for its ∞ and reads back
    /// as written: a session holding it is not refused.
    #[test]
    fn a_search_with_infinite_errors_reads_back_from_json() {
        let pose = Isometry3::translation(1.0, 2.0, 3.0);
        let candidate = Candidate {
            entry: 0,
            site: Site::Vertex(2),
            point_model: Point3::origin(),
            k1: 0.1,
            k2: 0.05,
            curvature_distance: 0.0,
            side: 0,
        };
        let step = SearchStep {
            kind: StepKind::Start,
            site: Site::Vertex(2),
            point_model: Point3::origin(),
            theta: 0.25,
            error: f64::INFINITY,
            model_from_data: pose,
            theta_profile: vec![(0.0, 0.125), (0.5, f64::INFINITY), (1.0, 0.5)],
            evaluations: 9,
        };
        let trace = SearchTrace {
            candidate_rank: 0,
            candidate,
            steps: vec![step.clone(), SearchStep { error: 0.25, ..step }],
            registration: Registration {
                error: f64::INFINITY,
                contact_model: Point3::origin(),
                model_from_data: pose,
                site: Site::Vertex(2),
            },
            interrupted: false,
            from_screened: false,
            contended: false,
        };
        let text = serde_json::to_string(&trace).unwrap();
        assert!(text.contains(r#""error":null"#) && text.contains("[0.5,null]") && text.contains(r#""error":0.25"#), "{text}");
        let back: SearchTrace = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"));
        assert_eq!(back, trace);
    }
}
