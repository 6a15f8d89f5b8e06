//! The closed-form pipeline against exact geometry: estimated curvature vs. the fundamental
//! forms, localization, recognition, and invariance to the unknown sensor frame.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tactus::geometry::surface::{curvature_at, tangent_frame};
use tactus::recognition::simulate_on_model;
use tactus::recognition::{ModelGeometry, ModelStatus, RecognizeParams, recognize};
use tactus::touch::simulate::{ContactSpec, SimulateParams, closed_form_sections, finish_touch};
use tactus::touch::{EstimateParams, estimate_contact};

use crate::support::closed_form;

const FAMILIES: [&str; 9] = [
    "ellipsoid",
    "elliptic_paraboloid",
    "monkey_saddle",
    "crossed_trough",
    "cylinder_d50",
    "cylinder_d94",
    "elliptic_cylinder",
    "sphere_r33",
    "torus",
];

/// Curve spacing suited to each model's size (unitless simulation surfaces vs. millimetre objects).
fn spacing_for(name: &str) -> f64 {
    if ["ellipsoid", "elliptic_paraboloid", "monkey_saddle", "crossed_trough"].contains(&name) { 0.01 } else { 0.5 }
}

#[test]
fn curvature_from_three_exact_curves_matches_the_fundamental_forms_on_every_family() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for name in FAMILIES {
        let model = closed_form(name);
        let ModelGeometry::ClosedForm(spec) = &model.geometry else { unreachable!() };
        let s = spec.surface.as_ref();
        let d = spec.domain;
        let mut checked = 0;
        while checked < 5 {
            let (eu, ev) = d.extent();
            let u = rng.random_range(d.u.0 + 0.2 * eu..d.u.1 - 0.2 * eu);
            let v = rng.random_range(d.v.0 + 0.2 * ev..d.v.1 - 0.2 * ev);
            let exact = curvature_at(s, u, v).unwrap();
            let (p, t1, _, _) = tangent_frame(s, u, v).unwrap();
            let params = SimulateParams {
                n_points: 21,
                spacing_mm: spacing_for(name) * 0.2,
                noise_mm: 0.0,
                rigid_motion: false,
                ..Default::default()
            };
            let curves = closed_form_sections(s, &p, &(t1 + 0.3 * exact.dir2), &params).unwrap();
            let mut r = ChaCha8Rng::seed_from_u64(1);
            let (touch, _) = finish_touch(name, &curves, &p, &exact.normal, &params, 1, &mut r);
            let est = estimate_contact(
                &touch,
                &EstimateParams {
                    half_window: 0,
                    degree: 4,
                    noise_ref_mm: 0.0,
                    max_points_per_curve: 0,
                    coarse_points_per_curve: 21,
                    coarse_spacing_mm: 1.2,
                },
            )
            .unwrap();
            // Compare with the estimate's sign convention: its normal is on the convex side.
            let (k1, k2) = if est.normal.dot(&exact.normal) > 0.0 { (exact.k1, exact.k2) } else { (-exact.k2, -exact.k1) };
            let scale = k1.abs().max(k2.abs()).max(1e-9);
            assert!(
                (est.k1 - k1).abs() <= 1e-3 * scale && (est.k2 - k2).abs() <= 1e-3 * scale,
                "{name} at ({u:.3}, {v:.3}): estimated ({:.6}, {:.6}), exact ({k1:.6}, {k2:.6})",
                est.k1,
                est.k2
            );
            assert!(est.normal.dot(&exact.normal).abs() > 1.0 - 1e-6, "{name}: normal off");
            checked += 1;
        }
    }
}

#[test]
fn curvature_under_noise_is_within_five_percent_on_the_paraboloid_and_the_ellipsoid() {
    for name in ["elliptic_paraboloid", "ellipsoid"] {
        let model = closed_form(name);
        let sim = tactus::experiment::simulation_sampling();
        let mut rel_errors = Vec::new();
        for seed in 0..10u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let (touch, truth) = simulate_on_model(&model, ContactSpec::Random, &sim, seed, &mut rng).unwrap();
            let ModelGeometry::ClosedForm(spec) = &model.geometry else { unreachable!() };
            let p = truth.contact();
            let est = estimate_contact(&touch, &tactus::cli::experiment::closed_form_params().estimate).unwrap();
            // Exact curvature at the true contact, found by the table's nearest parameters.
            let e = model.table.entries.iter().min_by(|a, b| (a.point - p).norm().total_cmp(&(b.point - p).norm())).unwrap();
            let tactus::trace::Site::Uv { u: u0, v: v0 } = e.site else { unreachable!() };
            let (u, v, dist) = tactus::geometry::surface::closest_point(spec.surface.as_ref(), &spec.domain, &p, u0, v0);
            assert!(dist < 1e-9, "closest point found");
            let exact = curvature_at(spec.surface.as_ref(), u, v).unwrap();
            let scale = exact.k1.abs().max(exact.k2.abs());
            let err = (est.k1 - exact.k1).abs().max((est.k2 - exact.k2).abs()) / scale;
            rel_errors.push(err);
        }
        let worst = rel_errors.iter().copied().fold(0.0, f64::max);
        assert!(worst <= 0.05, "{name}: worst relative curvature error {worst:.4} over 10 noisy touches: {rel_errors:?}");
    }
}

#[test]
fn a_rigid_motion_of_the_touch_changes_neither_the_answer_nor_the_contact() {
    let db: Vec<_> = ["ellipsoid", "elliptic_paraboloid"].map(closed_form).into_iter().collect();
    let model = &db[0];
    let sim = SimulateParams { rigid_motion: false, ..tactus::experiment::simulation_sampling() };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (touch, _) = simulate_on_model(model, ContactSpec::Uv(1.0, 0.4), &sim, 3, &mut rng).unwrap();
    let params = tactus::cli::experiment::closed_form_params();
    let base = recognize(&db, &touch, &params).unwrap();
    let rotation = tactus::touch::simulate::random_rotation(&mut rng);
    let moved = touch.transformed(&rotation, &Vector3::new(40.0, -25.0, 12.5));
    let after = recognize(&db, &moved, &params).unwrap();
    assert_eq!(base.recognized.as_deref(), Some("ellipsoid"));
    assert_eq!(after.recognized, base.recognized);
    // Up to the ellipsoid's symmetries: mirror-image placements fit equally well, and rounding
    // may pick either.
    let shift = tactus::experiment::localization_error(model, &after.best().unwrap().contact_model, &base.best().unwrap().contact_model);
    assert!(shift < 1e-6 * model.size_mm(), "contact moved by {shift:e} under a rigid motion (model size {})", model.size_mm());
}

#[test]
fn the_paper_worked_example_on_the_paraboloid_localizes_near_the_truth() {
    let model = closed_form("elliptic_paraboloid");
    let sim = tactus::experiment::simulation_sampling();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (touch, truth) = simulate_on_model(&model, ContactSpec::Uv(1.21, 0.43), &sim, 1, &mut rng).unwrap();
    let r = recognize(std::slice::from_ref(&model), &touch, &tactus::cli::experiment::closed_form_params()).unwrap();
    let m = &r.models[0];
    assert!(!m.candidates.is_empty());
    let err = tactus::experiment::localization_error(&model, &m.best().unwrap().contact_model, &truth.contact());
    assert!(err < 0.5 * sim.spacing_mm, "localization error {err} vs spacing {}", sim.spacing_mm);
    // Every search ends no worse than it started, and its steps never increase the error; a
    // registration measured again by the closest point (the last step) is, near the surface and
    // inside the domain, where the Taylor distance put it.
    let mut measured = 0;
    for s in &m.searches {
        for w in s.steps.windows(2) {
            if w[1].kind == tactus::trace::StepKind::Measured {
                measured += 1;
                assert!((w[1].error - w[0].error).abs() <= 1e-3 * w[0].error + 1e-9, "measured {} after {}", w[1].error, w[0].error);
            } else {
                assert!(w[1].error <= w[0].error + 1e-12, "a descent step increased the error");
            }
        }
        assert_eq!(s.steps.last().unwrap().error, s.registration.error);
    }
    assert!(measured >= 1, "the best registration is measured again");
}

#[test]
fn recognition_rejects_models_without_candidates_and_ranks_the_right_one_first() {
    // With the touch's noise (±0.1 mm) the lookup box is wide: the cylinder and the torus get
    // candidates. A marble (radius 5 mm, curvature 0.2 mm⁻¹) gets none.
    let marble_dir = crate::support::scratch("marble");
    let marble = crate::support::write(&marble_dir, "marble.toml", "family = \"sphere\"\nradius = 5.0\n");
    let mut db: Vec<_> = ["sphere_r33", "cylinder_d94", "torus"].map(closed_form).into_iter().collect();
    db.push(tactus::recognition::Model::load(&marble, &tactus::recognition::TableParams::default()).unwrap());
    let sim = tactus::experiment::real_object_sampling();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (touch, _) = simulate_on_model(&db[0], ContactSpec::Random, &sim, 11, &mut rng).unwrap();
    let params = RecognizeParams::default();
    let r = recognize(&db, &touch, &params).unwrap();
    let ranking: Vec<_> = r.models.iter().map(|m| (m.name.as_str(), m.status, m.candidates.len(), m.error())).collect();
    assert_eq!(r.recognized.as_deref(), Some("sphere_r33"), "{ranking:?}");
    assert!(!r.widened, "the sphere fits to the noise: no second, wider lookup ({ranking:?})");
    // No entry of the marble's table falls in the lookup box (either side): it is rejected
    // without a search and ranked last, after every registered model.
    for (side, e) in r.estimates.iter().enumerate() {
        let tol = params.lookup.effective_tolerance(e.curvature_sigma);
        let inside = db[3].table.entries.iter().filter(|t| (t.k1 - e.k1).abs() <= tol && (t.k2 - e.k2).abs() <= tol).count();
        assert_eq!(inside, 0, "side {side}: {inside} marble entries within {tol} of ({}, {})", e.k1, e.k2);
    }
    let marble = r.models.last().unwrap();
    assert_eq!((marble.name.as_str(), marble.status), ("marble", ModelStatus::NoCandidates), "{ranking:?}");
    assert!(marble.candidates.is_empty() && marble.searches.is_empty() && marble.error().is_none());
    assert!(r.models[..3].iter().all(|m| m.status == ModelStatus::Ok && m.error().is_some()), "{ranking:?}");
    // The sphere's error is near the noise level, and its pose puts the data contact on the
    // sphere at the reported contact.
    let best = r.best().unwrap();
    assert!(best.error < 0.1, "error {}", best.error);
    let p = best.model_from_data * touch.contact_point();
    assert!((p.coords.norm() - 33.0).abs() < 0.3, "the data contact lands {} mm from the centre", p.coords.norm());
    assert!((p - best.contact_model).norm() < 0.3, "pose maps the contact to {p:?}, reported {:?}", best.contact_model);
}

/// A touch sampled far more densely than the method's (1,201 samples per curve at 0.02 mm, as a
/// sensor read at a high rate gives) is averaged down to the method's 21 samples per
/// curve before the estimate and the registration: its six-sample fit windows then span 7.1 mm
/// of the sphere in means of 59 samples, not 0.12 mm of noise, and it is registered on 63
/// points, not 3,603.
#[test]
fn a_densely_sampled_touch_is_averaged_down_estimated_and_recognized() {
    let db: Vec<_> = ["sphere_r33", "cylinder_d50", "cylinder_d94"].map(closed_form).into_iter().collect();
    let exact = 1.0 / 33.0;
    let off = |k1: f64, k2: f64| (k1 - exact).abs().max((k2 - exact).abs()) / exact;
    let dense = SimulateParams { n_points: 1201, spacing_mm: 0.02, noise_mm: 0.1, ..Default::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (touch, _) = simulate_on_model(&db[0], ContactSpec::Random, &dense, 11, &mut rng).unwrap();
    let r = recognize(&db, &touch, &RecognizeParams::default()).unwrap();
    assert_eq!(r.recognized.as_deref(), Some("sphere_r33"), "{:?}", r.verdict());
    assert_eq!(r.averaged, 59, "1.2 mm over 0.02 mm, odd");
    assert!(r.verdict().iter().any(|l| l.contains("averaged 59 samples to a point")), "{:?}", r.verdict());
    let e = &r.estimates[0];
    // Every 59th sample from the contact's: 21 per curve.
    assert_eq!(e.local_points.len(), 3 * 21);
    let averaged = off(e.k1, e.k2);
    assert!(averaged < 0.05, "averaged: k1 {}, k2 {}, exact {exact}", e.k1, e.k2);
    // The same estimate on every sample fits six samples of noise on each side.
    let every = EstimateParams { max_points_per_curve: 0, ..EstimateParams::default() };
    let raw = estimate_contact(&touch, &every).unwrap();
    assert!(off(raw.k1, raw.k2) > 10.0, "raw: k1 {}, k2 {}", raw.k1, raw.k2);
    assert_eq!(raw.local_points.len(), 3 * 1201);
    // Over twelve such touches the averaged estimate stays within 5% of the sphere's curvature,
    // which the same touches read every 20th sample (61 at 0.4 mm) are far from.
    for seed in 0..12u64 {
        let sparse = SimulateParams { n_points: 61, spacing_mm: 0.4, ..dense };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (fine, _) = simulate_on_model(&db[0], ContactSpec::Random, &dense, seed, &mut rng).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (read, _) = simulate_on_model(&db[0], ContactSpec::Random, &sparse, seed, &mut rng).unwrap();
        let a = estimate_contact(&fine, &EstimateParams::default()).unwrap();
        let b = estimate_contact(&read, &EstimateParams::default()).unwrap();
        assert!(
            off(a.k1, a.k2) < 0.05 && off(a.k1, a.k2) < off(b.k1, b.k2),
            "seed {seed}: {} against {}",
            off(a.k1, a.k2),
            off(b.k1, b.k2)
        );
    }
}

/// The recipe of `tactus simulate --model M --seed S` (21 samples 1.2 mm apart, ±0.1 mm, the
/// planes 60° apart, a random contact and rigid motion).
fn simulated(model: &tactus::recognition::Model, seed: u64) -> tactus::touch::Touch {
    let params =
        SimulateParams { n_points: 21, spacing_mm: 1.2, plane_angle_deg: 60.0, noise_mm: 0.1, rigid_motion: true, translation_mm: 100.0 };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    simulate_on_model(model, ContactSpec::Random, &params, seed, &mut rng).unwrap().0
}

/// A closed form's Taylor distance `|f| / ‖∇f‖` is to its whole implicit surface, which goes on
/// past the model's domain: sphere touches registered onto the monkey saddle far beyond its
/// domain fitted below their floor there, and the saddle was named at 0.77–0.97 (these four
/// seeds, against the nine bundled closed forms). Registrations that could be a model's best
/// are now measured by the closest point on the domain: the sphere is named, and the saddle's
/// error is that of a surface that does not fit. On a cylinder, whose location along the axis is
/// not determined, the Taylor search also slides past the ends; searched again with the closest
/// point, the cylinder keeps the fit it has inside its domain (three seeds that came out unknown
/// when such registrations were only measured).
#[test]
fn closed_form_registrations_beyond_their_domain_are_measured_and_searched_again() {
    let db: Vec<_> = FAMILIES.map(closed_form).into_iter().collect();
    // The wider passes run as the ratio alone sets them off: they register the saddle, whose
    // curvature the sphere's touch does not have (a sphere fit whose residuals look like
    // noise would spare them).
    let mut params = RecognizeParams::default();
    params.widen.white_ratio = 0.0;
    let by_name = |r: &tactus::recognition::Recognition, name: &str| r.models.iter().find(|m| m.name == name).unwrap().clone();
    for seed in [101, 105, 107] {
        let touch = simulated(&db[7], seed);
        let r = recognize(&db, &touch, &params).unwrap();
        let saddle = by_name(&r, "monkey_saddle");
        assert_eq!(r.recognized.as_deref(), Some("sphere_r33"), "seed {seed}: saddle at {:?}", saddle.fit_ratio());
        assert!(saddle.fit_ratio().unwrap() > 5.0, "seed {seed}: the saddle fits at {:?} × its floor", saddle.fit_ratio());
        // The saddle's best registration is reported at its closest-point error, far above
        // what the Taylor distance gives for the same pose.
        let best = saddle.best().unwrap();
        let side = saddle.searches[saddle.best_search.unwrap()].candidate.side as usize;
        let tactus::recognition::ModelGeometry::ClosedForm(spec) = &db[2].geometry else { unreachable!() };
        let exact = tactus::recognition::recognize::exact_error(spec, &r.estimates[side], &best.model_from_data, best.site);
        assert_eq!(exact.to_bits(), best.error.to_bits(), "seed {seed}: {exact} against {}", best.error);
        let mut sp = params.search.superposer(&db[2], &r.estimates[side]);
        let taylor = tactus::recognition::search::pose_error(&mut sp, &best.model_from_data);
        assert!(taylor < 0.5 * exact, "seed {seed}: the Taylor distance {taylor} against {exact}");
    }
    for seed in [104, 106, 114] {
        let touch = simulated(&db[4], seed);
        let r = recognize(&db, &touch, &params).unwrap();
        assert_eq!(r.recognized.as_deref(), Some("cylinder_d50"), "seed {seed}");
        let best = r.best().unwrap();
        assert!(best.contact_model.z.abs() < 60.0, "seed {seed}: the contact {:?} is past the cylinder's end", best.contact_model);
    }
}

/// A touch a millionth of a sphere touch's size (24 nm across) fits every model far below its
/// floor; it was answered with a model at a probability of 0.000 while another had 0.96. It is
/// now unknown, saying why.
#[test]
fn a_touch_narrower_than_ten_floors_is_answered_unknown_as_too_small() {
    let db: Vec<_> = ["sphere_r33", "cylinder_d94", "torus"].map(closed_form).into_iter().collect();
    let mut touch = simulated(&db[0], 101);
    for curve in &mut touch.curves {
        for p in curve.iter_mut() {
            *p *= 1e-6;
        }
    }
    touch.contact = touch.contact.map(|c| c * 1e-6);
    let r = recognize(&db, &touch, &RecognizeParams::default()).unwrap();
    assert_eq!(r.recognized, None);
    let why = r.unknown.as_deref().unwrap_or_default();
    assert!(why.contains("too small to tell the models apart") && why.contains("µm"), "{why}");
    // The sphere touch itself is named.
    let r = recognize(&db, &simulated(&db[0], 101), &RecognizeParams::default()).unwrap();
    assert_eq!(r.recognized.as_deref(), Some("sphere_r33"), "{:?}", r.unknown);
    // Three such touches of one still object, together: unknown as well.
    let still = SimulateParams { rigid_motion: false, ..tactus::experiment::mesh_sampling() };
    let tiny: Vec<tactus::touch::Touch> = (0..3)
        .map(|k| {
            let mut rng = ChaCha8Rng::seed_from_u64(300 + k);
            let mut t = simulate_on_model(&db[0], ContactSpec::Random, &still, 300 + k, &mut rng).unwrap().0;
            for p in t.curves.iter_mut().flatten() {
                *p *= 1e-6;
            }
            t.contact = t.contact.map(|c| c * 1e-6);
            t
        })
        .collect();
    let joint = tactus::recognition::JointParams::default();
    let (_, prefixes) =
        tactus::recognition::recognize_sequence(&db, &tiny, &RecognizeParams::default(), &joint, &Default::default()).unwrap();
    for (k, j) in prefixes.iter().enumerate() {
        assert_eq!(j.recognized, None, "after {} touches", k + 1);
        assert!(j.unknown.as_deref().unwrap_or_default().contains("too small to tell the models apart"), "{:?}", j.unknown);
    }
}

/// Several touches of one still object are placed jointly by a refinement that uses the same
/// Taylor distance, so it too can carry a closed form's placement past its domain. Three cases
/// (touches simulated with no motion, `tactus simulate --no-motion --count 3 --seed S`):
/// - two sphere touches, the sphere left out: the elliptic paraboloid's contacts went 2 m up
///   its implicit surface, where it ranked first at 10 × the floor (now 155 ×);
/// - two elliptic-cylinder touches, the elliptic cylinder left out: the elliptic paraboloid was
///   named at a probability of 1.000;
/// - two cylinder touches 55 mm apart along the axis: the cylinder was named with one contact
///   55 mm past its end.
///
/// A closed form's joint placements are now measured on its domain, and one that came out
/// farther off is slid back along the motion its implicit surface leaves free and refined with
/// the closest point on the domain.
#[test]
fn joint_placements_on_closed_forms_are_measured_on_their_domain() {
    let params = RecognizeParams::default();
    let joint = tactus::recognition::JointParams::default();
    let still = SimulateParams { rigid_motion: false, ..SimulateParams::default() };
    let jointly = |touched: &str, left_out: bool, seeds: [u64; 2]| {
        let db: Vec<_> = FAMILIES.iter().filter(|&&f| !left_out || f != touched).map(|f| closed_form(f)).collect();
        let model = closed_form(touched);
        let touches: Vec<tactus::touch::Touch> = seeds
            .map(|seed| simulate_on_model(&model, ContactSpec::Random, &still, seed, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap().0)
            .into();
        let (singles, prefixes) = tactus::recognition::recognize_sequence(&db, &touches, &params, &joint, &Default::default()).unwrap();
        (db, touches, singles, prefixes[1].clone())
    };
    // The Taylor error of a model's joint placement, beside the measured one.
    let errors = |db: &[tactus::recognition::Model],
                  touches: &[tactus::touch::Touch],
                  singles: &[tactus::recognition::Recognition],
                  both: &tactus::recognition::JointRecognition,
                  name: &str| {
        // The points the joint recognition scores (a touch of many samples is averaged down).
        let all: Vec<_> =
            touches.iter().flat_map(|t| params.estimate.coarsened(t).0.curves.iter().flatten().copied().collect::<Vec<_>>()).collect();
        let model = db.iter().find(|m| m.name == name).unwrap();
        let best = both.model(name).unwrap().best().unwrap().clone();
        let mut sp = params.search.superposer(model, &singles[0].estimates[0]);
        (best.error, tactus::recognition::search::pose_error_points(&mut sp, &best.model_from_data, &all), best)
    };

    let (db, touches, singles, both) = jointly("sphere_r33", true, [540, 541]);
    assert_eq!(both.recognized, None, "{:?}", both.verdict());
    // Its placement slid back from 2 m out, and measured there it does not fit.
    let (exact, _, best) = errors(&db, &touches, &singles, &both, "elliptic_paraboloid");
    assert!(best.contacts_model.iter().all(|c| c.z.abs() < 100.0), "{:?}", best.contacts_model);
    assert!(exact > 1.0, "the paraboloid's placement, measured: {exact} mm");
    assert_ne!(both.models[0].name, "elliptic_paraboloid");
    // A placement that lies on its domain keeps its error.
    let (exact, taylor, _) = errors(&db, &touches, &singles, &both, "cylinder_d50");
    assert!((exact - taylor).abs() < 0.01 * taylor, "the cylinder's placement: Taylor {taylor} mm, measured {exact} mm");

    let (_, _, _, both) = jointly("elliptic_cylinder", true, [750, 751]);
    assert_eq!(both.recognized, None, "{:?}", both.verdict());

    let (db, touches, singles, both) = jointly("cylinder_d50", false, [710, 711]);
    assert_eq!(both.recognized.as_deref(), Some("cylinder_d50"), "{:?}", both.verdict());
    let (exact, taylor, best) = errors(&db, &touches, &singles, &both, "cylinder_d50");
    // Its half-height is 60 mm; the two contacts are 55 mm apart along the axis.
    assert!(best.contacts_model.iter().all(|c| c.z.abs() < 59.0), "past an end: {:?}", best.contacts_model);
    assert!((exact - taylor).abs() < 0.01 * taylor, "the cylinder's placement: Taylor {taylor} mm, measured {exact} mm");
    assert!(both.fit_ratio().unwrap() < 1.3, "the cylinder fits at {:?} × its floor", both.fit_ratio());
    // Its location is not determined (it turns about its axis and slides along it), but no two
    // placements on it are farther apart than its size (the linearized slack said 1,000 mm).
    let size = db.iter().find(|m| m.name == "cylinder_d50").unwrap().size_mm();
    let spread = both.location_spread_mm().unwrap();
    assert!(both.location_determined() == Some(false) && spread <= size, "{spread} mm apart on a model {size} mm across");
}

#[test]
fn a_touch_on_a_torus_leaves_its_location_free_to_turn_and_one_on_an_ellipsoid_does_not() {
    // The searches of one touch on a torus can all end where they started, but the torus turns
    // on its axis under the touch: the winner's slack says how far the contact can go.
    let dir = crate::support::scratch("slack");
    let ellipsoid = crate::support::write(&dir, "egg.toml", "family = \"ellipsoid\"\na = 40.0\nb = 30.0\nc = 20.0\n");
    let egg = tactus::recognition::Model::load(&ellipsoid, &tactus::recognition::TableParams::default()).unwrap();
    let torus = closed_form("torus");
    let touch_on = |model: &tactus::recognition::Model, seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        simulate_on_model(model, ContactSpec::Random, &SimulateParams::default(), seed, &mut rng).unwrap()
    };
    let slack = |model: &tactus::recognition::Model, seed: u64| {
        let (touch, _) = touch_on(model, seed);
        let r = recognize(std::slice::from_ref(model), &touch, &RecognizeParams::default()).unwrap();
        let winner = &r.models[0];
        let searches = winner.location_spread_mm(r.indistinguishable_mm().unwrap()).unwrap();
        (winner.slack_mm.unwrap(), r.location_determined().unwrap(), r.location_spread_mm().unwrap(), searches)
    };
    for seed in [3, 4, 5] {
        let (free, determined, spread, searches) = slack(&torus, seed);
        // A turn of the torus moves the contact along a circle of radius 25–55 mm; the slack is
        // at most the model's size (its bounding box's diagonal).
        assert!(free > 20.0 && free <= torus.size_mm() + 1e-9, "torus seed {seed}: slack {free} mm");
        // The searches ended closer together than the turn reaches: the slack sets the spread.
        assert!(
            !determined && spread == free && searches < free,
            "torus seed {seed}: spread {spread} mm, slack {free} mm, searches {searches} mm"
        );
        let touch = touch_on(&torus, seed).0;
        let r = recognize(std::slice::from_ref(&torus), &touch, &RecognizeParams::default()).unwrap();
        let verdict = r.verdict();
        assert!(
            verdict.iter().any(|l| l.starts_with("location: not determined, the touch fits as well with its contact moved")),
            "{verdict:?}"
        );
        // The joint answer of this one touch (a sequence's first) says the same, so the stop
        // rule does not decide on it.
        let joint = tactus::recognition::JointRecognition::from_single(&r, &touch, &tactus::recognition::JointParams::default());
        assert_eq!(joint.location_determined(), Some(false));
        assert_eq!(joint.location_spread_mm(), r.location_spread_mm());
        // The ellipsoid's curvature changes under the touch wherever it goes: no motion is
        // free, though a smooth stretch constrains one weakly (its searches may still end at
        // its symmetric images, which the spread shows).
        let (held, ..) = slack(&egg, seed);
        assert!(held < 0.25 * free, "seed {seed}: ellipsoid slack {held} mm, torus {free} mm");
    }
}
