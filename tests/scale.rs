//! Searching a database in less than its full cost: a screening budget over the whole
//! database, chosen by height rings or nearest curvature first (on by default), and a scan of only the models that
//! fitted nearly as well as the best (off by default). These tests show what each keeps and
//! what it drops.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tactus::recognition::simulate_on_model;
use tactus::recognition::{ModelGeometry, ModelStatus, RecognizeParams, recognize};
use tactus::touch::simulate::{ContactSpec, SimulateParams};

use crate::support::meshes;

#[test]
fn a_screening_budget_keeps_the_candidates_nearest_in_curvature_across_the_database() {
    let db = meshes(&["mug", "teddy_bear", "bowl"]);
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let (touch, _) = simulate_on_model(&db[1], ContactSpec::Random, &SimulateParams::default(), 23, &mut rng).unwrap();
    // The first pass alone, so that the lookups compared are the same ones.
    let mut first = RecognizeParams::default();
    first.widen.ratio = 0.0;
    first.widen.scan_ratio = 0.0;
    first.screen.budget = 0;
    let free = recognize(&db, &touch, &first).unwrap();
    let total: usize = free.models.iter().map(|m| m.candidates.len()).sum();
    assert!(total > 60, "{total} candidates");
    assert!(free.models.iter().all(|m| m.over_budget == 0));
    assert!(!free.verdict().iter().any(|l| l.starts_with("budget:")));
    // A budget above the lookups changes nothing.
    let mut roomy = first;
    roomy.screen.budget = total;
    let same = recognize(&db, &touch, &roomy).unwrap();
    for (a, b) in free.models.iter().zip(&same.models) {
        assert_eq!((a.error(), a.candidates.len(), b.over_budget), (b.error(), b.candidates.len(), 0), "{}", a.name);
    }
    let budget = total / 3;
    let mut tight = first;
    tight.screen.budget = budget;
    let cut = recognize(&db, &touch, &tight).unwrap();
    let kept: usize = cut.models.iter().map(|m| m.candidates.len()).sum();
    assert_eq!(kept, budget);
    let mut worst_kept = 0.0f64;
    let mut best_dropped = f64::INFINITY;
    for m in &cut.models {
        let full = free.model(&m.name).unwrap();
        // Each model keeps a prefix of its own lookup and says whether it lost the rest.
        assert!(m.candidates.len() + m.over_budget <= full.candidates.len(), "{}", m.name);
        assert_eq!(m.over_budget > 0, m.candidates.len() < full.candidates.len(), "{}", m.name);
        for (a, b) in m.candidates.iter().zip(&full.candidates) {
            assert_eq!((a.entry, a.side), (b.entry, b.side), "{}", m.name);
        }
        worst_kept = m.candidates.iter().map(|c| c.curvature_distance).fold(worst_kept, f64::max);
        best_dropped = full.candidates[m.candidates.len()..].iter().map(|c| c.curvature_distance).fold(best_dropped, f64::min);
        if m.candidates.is_empty() {
            assert_eq!(m.status, ModelStatus::NoCandidates, "{}", m.name);
        }
    }
    // Across the database: nothing kept is farther in curvature than anything dropped.
    assert!(worst_kept <= best_dropped, "kept up to {worst_kept}, dropped from {best_dropped}");
    let line = cut.verdict().into_iter().find(|l| l.starts_with("budget:")).expect("the verdict states the budget");
    let cut_models = cut.models.iter().filter(|m| m.over_budget > 0).count();
    assert!(cut_models > 0);
    assert!(line.contains(&format!("{cut_models} of 3 models left candidates unscreened")), "{line}");
    // Looked up per model, the lookups are the same and every candidate left out is counted.
    let mut per_model = tight;
    per_model.lookup_per_model = true;
    let counted = recognize(&db, &touch, &per_model).unwrap();
    for m in &counted.models {
        let (a, full) = (cut.model(&m.name).unwrap(), free.model(&m.name).unwrap());
        assert_eq!(m.candidates, a.candidates, "{}", m.name);
        assert_eq!((m.error(), m.over_budget > 0), (a.error(), a.over_budget > 0), "{}", m.name);
        assert_eq!(m.candidates.len() + m.over_budget, full.candidates.len(), "{}", m.name);
    }
    assert!(!cut.budget_lifted);
    // When nothing fits to the floor (here: a trigger every fit exceeds), the first pass runs
    // again without the budget before the wider pass, and each model keeps its better fit.
    let mut strict = tight;
    strict.widen.ratio = 1e-6;
    strict.widen.white_ratio = 0.0;
    let lifted = recognize(&db, &touch, &strict).unwrap();
    assert!(lifted.budget_lifted && lifted.widened);
    assert!(lifted.models.iter().all(|m| m.over_budget == 0));
    for m in &lifted.models {
        let (a, b) = (cut.model(&m.name).unwrap().error(), free.model(&m.name).unwrap().error());
        let bound = a.into_iter().chain(b).fold(f64::INFINITY, f64::min);
        assert!(m.error().unwrap_or(f64::INFINITY) <= bound, "{}: {:?} against {a:?} and {b:?}", m.name, m.error());
    }
    assert!(lifted.verdict().iter().any(|l| l.contains("every lookup was screened in full")), "{:?}", lifted.verdict());
}

#[test]
fn a_budget_by_height_rings_keeps_the_best_ring_scores_across_the_database_and_a_short_touch_falls_back_on_curvature() {
    use tactus::recognition::rings::{RING_ANGLES, RING_MU, RING_RADII_MM, SideRings};
    use tactus::recognition::{LookupParams, Model};
    let db = meshes(&["mug", "teddy_bear", "bowl"]);
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let (touch, truth) = simulate_on_model(&db[1], ContactSpec::Random, &SimulateParams::default(), 23, &mut rng).unwrap();
    // The first pass alone, never lifted.
    let mut first = RecognizeParams::default();
    first.widen.ratio = 0.0;
    first.widen.scan_ratio = 0.0;
    first.screen.alternatives = 0;
    first.screen.budget = 40;
    assert_eq!(first.screen.ring_box_scale, 0.0, "off by default");
    first.screen.ring_box_scale = tactus::recognition::recognize::RING_BOX_SCALE_MEASURED;
    assert!(first.screen.ring_box_scale > first.lookup.sigma_scale && first.screen.ring_candidates > first.screen.candidates);
    let by_rings = recognize(&db, &touch, &first).unwrap();
    assert!(!by_rings.budget_lifted && by_rings.budget_by_rings);
    let line = by_rings.verdict().into_iter().find(|l| l.starts_with("budget:")).expect("the verdict states the budget");
    assert!(line.contains("unscreened for better-matching ones"), "{line}");
    assert_eq!(by_rings.models.iter().map(|m| m.candidates.len()).sum::<usize>(), 40);
    // Every candidate of every model's wider lookup, scored as the budget scores them.
    let sides: Vec<SideRings> = by_rings.estimates.iter().map(|e| SideRings::of(e, &RING_RADII_MM)).collect();
    assert!(sides.iter().any(SideRings::scores));
    let per = RING_RADII_MM.len() * RING_ANGLES;
    let score = |m: &Model, c: &tactus::trace::Candidate| {
        let ring = &m.rings().unwrap()[c.entry * per..(c.entry + 1) * per];
        sides[c.side as usize].score(ring, c.curvature_distance, RING_MU)
    };
    let (mut worst_kept, mut best_dropped) = (0.0f64, f64::INFINITY);
    for m in &db {
        let r = by_rings.model(&m.name).unwrap();
        let mut offered = Vec::new();
        for (side, e) in by_rings.estimates.iter().enumerate() {
            let radius = 1.0 / e.k1.abs().max(e.k2.abs()).max(1e-9);
            let lp = LookupParams {
                sigma_scale: first.screen.ring_box_scale,
                max_candidates: first.screen.ring_candidates,
                min_separation_mm: first.screen.lookup_separation_mm.min(radius),
                ..first.lookup
            };
            offered.extend(m.table.lookup(e.k1, e.k2, e.curvature_sigma, &lp, side as u8));
        }
        assert!(offered.len() > r.candidates.len(), "{}: {} offered", m.name, offered.len());
        // Each model keeps its best scores, in order, and says it lost the rest.
        let kept: Vec<f64> = r.candidates.iter().map(|c| score(m, c)).collect();
        assert!(kept.windows(2).all(|w| w[0] <= w[1]), "{}: {kept:?}", m.name);
        assert!(r.over_budget > 0, "{}", m.name);
        for c in &offered {
            let s = score(m, c);
            if r.candidates.iter().any(|k| k.entry == c.entry && k.side == c.side) {
                worst_kept = worst_kept.max(s);
            } else {
                best_dropped = best_dropped.min(s);
            }
        }
    }
    assert!(worst_kept <= best_dropped, "kept up to {worst_kept}, dropped from {best_dropped}");
    // The touched model wins, placed at the contact.
    assert_eq!(by_rings.recognized.as_deref(), Some("teddy_bear"), "{:?}", by_rings.verdict());
    let contact = by_rings.best().unwrap().contact_model;
    assert!((contact - truth.contact()).norm() < 1.0, "{contact} against {}", truth.contact());
    // Off, the budget keeps the candidates nearest in curvature: other candidates.
    let mut by_curvature = first;
    by_curvature.screen.ring_box_scale = 0.0;
    let near = recognize(&db, &touch, &by_curvature).unwrap();
    assert!(!near.budget_by_rings);
    assert!(near.verdict().iter().any(|l| l.contains("unscreened for nearer ones")), "{:?}", near.verdict());
    let entries = |r: &tactus::recognition::Recognition| -> Vec<Vec<(usize, u8)>> {
        db.iter().map(|m| r.model(&m.name).unwrap().candidates.iter().map(|c| (c.entry, c.side)).collect()).collect()
    };
    assert_ne!(entries(&near), entries(&by_rings));
    // A touch too short to reach the rings' radii is budgeted by curvature, as with them off.
    let short = SimulateParams { spacing_mm: 0.3, ..SimulateParams::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let (touch, _) = simulate_on_model(&db[1], ContactSpec::Random, &short, 29, &mut rng).unwrap();
    let (a, b) = (recognize(&db, &touch, &first).unwrap(), recognize(&db, &touch, &by_curvature).unwrap());
    assert!(a.estimates.iter().all(|e| !SideRings::of(e, &RING_RADII_MM).scores()));
    assert!(!a.budget_by_rings);
    assert_eq!(entries(&a), entries(&b));
}

#[test]
fn the_scan_searches_only_the_models_that_fitted_within_its_factor_of_the_best() {
    let db = meshes(&["hammer", "teddy_bear", "bowl"]);
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let (touch, _) = simulate_on_model(&db[0], ContactSpec::Random, &SimulateParams::default(), 41, &mut rng).unwrap();
    // A loaded model keeps no k-d tree; a patch normal, as the scan takes them, builds one.
    // The touched model's tree is built before the scans, which keep it (a pass lets go only
    // of the trees it built).
    let has_tree = |m: &tactus::recognition::Model| matches!(&m.geometry, ModelGeometry::Mesh(mesh) if mesh.has_kd_tree());
    assert!(db.iter().all(|m| !has_tree(m)));
    assert!(db[0].patch_frame_at(db[0].table.entries[0].site, 5.0).is_some() && has_tree(&db[0]));
    // A trigger every fit exceeds, so that the scan always runs.
    let mut every = RecognizeParams::default();
    every.widen.scan_ratio = 1e-6;
    every.widen.white_ratio = 0.0;
    // The full first pass in all three, so that only the scan differs.
    every.screen.budget = 0;
    let mut first = every;
    first.widen.scan_ratio = 0.0;
    let mut within = every;
    within.widen.scan_within = 2.0;
    let before = recognize(&db, &touch, &first).unwrap();
    let all = recognize(&db, &touch, &every).unwrap();
    let some = recognize(&db, &touch, &within).unwrap();
    assert!(all.scanned && some.scanned && !before.scanned);
    assert!(all.models.iter().all(|m| m.scanned), "{:?}", all.verdict());
    // The scan's patch normals built each model's k-d tree and let go of it once the model
    // was scanned; the next scan builds them again and finds the same.
    assert!(has_tree(&db[0]) && !has_tree(&db[1]) && !has_tree(&db[2]), "the scan kept a k-d tree it built");
    let again = recognize(&db, &touch, &every).unwrap();
    for m in &all.models {
        assert_eq!(m.error(), again.model(&m.name).unwrap().error(), "{}", m.name);
    }
    // Which models the factor keeps, from the fits before the scan.
    let ratio = |r: &tactus::recognition::Recognition, name: &str| r.model(name).and_then(|m| m.fit_ratio());
    let best = before.fit_ratio().unwrap();
    let kept: Vec<&str> = before.models.iter().filter(|m| m.fit_ratio().is_none_or(|z| z <= 2.0 * best)).map(|m| m.name.as_str()).collect();
    let scanned: Vec<&str> = some.models.iter().filter(|m| m.scanned).map(|m| m.name.as_str()).collect();
    let (mut kept_sorted, mut scanned_sorted) = (kept.clone(), scanned.clone());
    kept_sorted.sort_unstable();
    scanned_sorted.sort_unstable();
    assert_eq!(kept_sorted, scanned_sorted);
    assert!(!scanned.is_empty() && scanned.len() < db.len(), "scanned {scanned:?} of {}", db.len());
    for m in &some.models {
        if m.scanned {
            // A scanned model's result is the full scan's, bit for bit.
            assert_eq!(m.error(), all.model(&m.name).unwrap().error(), "{}", m.name);
        } else {
            // An unscanned one keeps its fit from before the scan.
            assert_eq!(m.error(), before.model(&m.name).unwrap().error(), "{}", m.name);
            assert!(ratio(&before, &m.name).unwrap() > 2.0 * best);
        }
    }
    // The pruned scan names the same model with the same error as the full one.
    assert_eq!(some.recognized, all.recognized);
    assert_eq!(some.recognized.as_deref(), Some("hammer"), "{:?}", some.verdict());
    assert_eq!(some.best().map(|b| b.error), all.best().map(|b| b.error));
    let fit = &some.verdict()[1];
    assert!(fit.contains(&format!("the tables of {} of 3 models scanned", scanned.len())), "{fit}");
    assert!(all.verdict()[1].contains("every table scanned"), "{:?}", all.verdict());
    // The scan's bound across the database (off by default): ten times the best fit before
    // the scan. It cuts placements, screens less and names the same model.
    assert_eq!((all.scan_bound_mm, all.cut_by_bound()), (None, 0));
    let mut bounded = every;
    bounded.widen.scan_bound = 10.0;
    let cut = recognize(&db, &touch, &bounded).unwrap();
    let bound = cut.scan_bound_mm.expect("the scan's bound is stated");
    assert!((bound - 10.0 * before.best().unwrap().error).abs() < 1e-12, "{bound}");
    assert!(cut.cut_by_bound() > 0 && cut.lift_cut_by_bound == 0);
    let screening = |r: &tactus::recognition::Recognition| r.models.iter().map(|m| m.all_screening_evaluations()).sum::<u64>();
    assert!(screening(&cut) < screening(&all), "{} against {}", screening(&cut), screening(&all));
    assert_eq!(cut.recognized, all.recognized);
    let line = format!("{} candidates placed nowhere within {bound:.4} mm", cut.cut_by_bound());
    assert!(cut.verdict()[1].contains(&line), "{:?}", cut.verdict());
}

#[test]
fn a_lifted_budget_screens_only_what_it_left_out_and_ends_as_a_pass_from_scratch() {
    let db = meshes(&["mug", "teddy_bear", "bowl"]);
    // Straight to the full lookups, and growing to them step by step.
    for (seed, growth) in [(23u64, 0usize), (24, 0), (23, 2)] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (touch, _) = simulate_on_model(&db[1], ContactSpec::Random, &SimulateParams::default(), seed, &mut rng).unwrap();
        // A small budget and a trigger every fit exceeds: the budget is always lifted.
        let mut reuse = RecognizeParams::default();
        reuse.screen.lift_growth = growth;
        reuse.screen.budget = 40;
        // A pass from scratch has no bound across the database (tested on its own below).
        reuse.screen.lift_bound = 0.0;
        reuse.widen.ratio = 1e-6;
        reuse.widen.scan_ratio = 0.0;
        reuse.widen.white_ratio = 0.0;
        let mut scratch = reuse;
        scratch.lift_from_scratch = true;
        let a = recognize(&db, &touch, &reuse).unwrap();
        let b = recognize(&db, &touch, &scratch).unwrap();
        assert!(a.budget_lifted && b.budget_lifted, "seed {seed}");
        assert_eq!(a.recognized, b.recognized, "seed {seed}");
        for (x, y) in a.models.iter().zip(&b.models) {
            // The same ranking, lookups, screening scores and registrations, bit for bit.
            assert_eq!(x.name, y.name, "seed {seed}");
            assert_eq!(x.candidates, y.candidates, "{} seed {seed}", x.name);
            assert_eq!(x.error(), y.error(), "{} seed {seed}", x.name);
            assert_eq!(x.best().map(|r| r.contact_model), y.best().map(|r| r.contact_model), "{} seed {seed}", x.name);
            assert_eq!(x.confidence, y.confidence, "{} seed {seed}", x.name);
        }
        // Every query counted once, and fewer of them: the budgeted prefix is not screened again.
        let queries = |r: &tactus::recognition::Recognition| r.models.iter().map(|m| m.evaluations()).sum::<u64>();
        assert!(queries(&a) < queries(&b), "seed {seed}: {} against {}", queries(&a), queries(&b));
    }
}

#[test]
fn a_lifted_budget_grows_until_the_answer_is_clear_or_stops_improving_and_ends_in_full_otherwise() {
    let db = meshes(&["mug", "teddy_bear", "bowl"]);
    let queries = |r: &tactus::recognition::Recognition| r.models.iter().map(|m| m.evaluations()).sum::<u64>();
    let mut stopped_early = 0;
    for seed in 60u64..68 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let truth = (seed % 3) as usize;
        let (touch, _) = simulate_on_model(&db[truth], ContactSpec::Random, &SimulateParams::default(), seed, &mut rng).unwrap();
        let mut grow = RecognizeParams::default();
        grow.screen.budget = 30;
        grow.screen.lift_growth = 2;
        grow.screen.lift_bound = 0.0;
        grow.widen.scan_ratio = 0.0;
        let mut straight = grow;
        straight.screen.lift_growth = 0;
        let a = recognize(&db, &touch, &grow).unwrap();
        let b = recognize(&db, &touch, &straight).unwrap();
        assert_eq!(a.budget_lifted, b.budget_lifted, "seed {seed}: the same first pass decides");
        assert_eq!(b.lift_budget, 0, "seed {seed}: straight to every lookup in full");
        if !a.budget_lifted {
            continue;
        }
        if a.lift_budget > 0 {
            // Stopped short of the full lookups at a budget of 30 × 2^k, some model still over
            // it: where the answer was clear (the best fit at the floor, a named model of
            // probability 0.9 or more), or where a step found no better fit.
            stopped_early += 1;
            assert!(a.lift_budget >= 60 && (a.lift_budget / 30).is_power_of_two(), "seed {seed}: {}", a.lift_budget);
            assert!(a.models.iter().any(|m| m.over_budget > 0), "seed {seed}");
            let clear = a.fit_ratio().unwrap() <= grow.widen.ratio
                && a.models.iter().map(|m| m.confidence).fold(0.0, f64::max) >= grow.screen.budget_confidence;
            assert!(clear != a.lift_unchanged, "seed {seed}: clear {clear}, unchanged {}", a.lift_unchanged);
            // A step that found no better fit stops the growth only at the floor.
            assert!(!a.lift_unchanged || a.fit_ratio().unwrap() <= grow.widen.ratio, "seed {seed}: {:?}", a.fit_ratio());
            assert!(queries(&a) < queries(&b), "seed {seed}: {} against {}", queries(&a), queries(&b));
            let why = if a.lift_unchanged { "whose step found no better fit" } else { "where the answer was clear" };
            let line = format!("the budget grew to the nearest {}, {why}", a.lift_budget);
            assert!(a.verdict().iter().any(|l| l.contains(&line)), "{:?}", a.verdict());
            assert_eq!(a.recognized, b.recognized, "seed {seed}");
        } else {
            // Grown past every lookup: each model has seen the full pass, and its fit is at
            // least as good as straight to it.
            assert!(a.models.iter().all(|m| m.over_budget == 0), "seed {seed}");
            for m in &a.models {
                let straight = b.model(&m.name).unwrap().error().unwrap_or(f64::INFINITY);
                assert!(m.error().unwrap_or(f64::INFINITY) <= straight, "{} seed {seed}", m.name);
            }
        }
    }
    assert!(stopped_early > 0, "no touch stopped before the full lookup");
    // A trigger no fit meets: the growth runs to the full lookup.
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let (touch, _) = simulate_on_model(&db[1], ContactSpec::Random, &SimulateParams::default(), 23, &mut rng).unwrap();
    let mut never = RecognizeParams::default();
    never.screen.budget = 30;
    never.screen.lift_growth = 2;
    never.widen.ratio = 1e-6;
    never.widen.scan_ratio = 0.0;
    never.widen.white_ratio = 0.0;
    let r = recognize(&db, &touch, &never).unwrap();
    assert!(r.budget_lifted && r.lift_budget == 0 && r.models.iter().all(|m| m.over_budget == 0));
    assert!(r.verdict().iter().any(|l| l.contains("every lookup was screened in full")), "{:?}", r.verdict());
}

#[test]
fn a_lifts_bound_across_the_database_cuts_far_placements_where_the_lift_ends_at_the_floor_and_is_undone_above_it() {
    let db = meshes(&["mug", "teddy_bear", "bowl"]);
    let queries = |r: &tactus::recognition::Recognition| r.models.iter().map(|m| m.all_screening_evaluations()).sum::<u64>();
    let (mut kept, mut undone) = (0, 0);
    for seed in [23u64, 24, 25, 26] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (touch, _) = simulate_on_model(&db[1], ContactSpec::Random, &SimulateParams::default(), seed, &mut rng).unwrap();
        // A small budget, so that the first pass lifts; no scan. The lift's trigger is the
        // widened pass's: 1.3 × the floor, which a bounded lift here ends below, and 1e-6,
        // which no fit meets.
        for trigger in [1.3, 1e-6] {
            let mut free = RecognizeParams::default();
            free.screen.budget = 40;
            free.screen.lift_bound = 0.0;
            free.widen.ratio = trigger;
            free.widen.scan_ratio = 0.0;
            free.widen.white_ratio = 0.0;
            let mut bounded = free;
            bounded.screen.lift_bound = 2.0;
            let a = recognize(&db, &touch, &free).unwrap();
            let b = recognize(&db, &touch, &bounded).unwrap();
            assert_eq!(a.budget_lifted, b.budget_lifted, "seed {seed}: the same first pass decides");
            if !a.budget_lifted {
                continue;
            }
            assert_eq!((a.lift_bound_mm, a.cut_by_bound(), a.lift_bound_undone), (None, 0, false), "seed {seed}: no bound");
            let bound = b.lift_bound_mm.expect("the bound is stated");
            // Twice the best fit before the lift, which the lift can only improve on.
            assert!(bound >= 2.0 * b.best().unwrap().error, "seed {seed}: {bound}");
            for m in &b.models {
                // A cut candidate has no score and no screened pose, so it is never searched.
                for t in &m.searches {
                    assert!(m.screening.get(t.candidate_rank).is_none_or(|x| x.is_finite()), "{} seed {seed}", m.name);
                }
            }
            if b.lift_cut_by_bound == 0 {
                continue;
            }
            if !b.lift_bound_undone {
                // Ended at the floor: fewer queries, the same answer at the same place.
                kept += 1;
                assert!(b.fit_ratio().unwrap() <= trigger, "seed {seed}: {:?}", b.fit_ratio());
                assert!(queries(&b) < queries(&a), "seed {seed}: {} against {}", queries(&b), queries(&a));
                assert_eq!(a.recognized, b.recognized, "seed {seed}");
                assert!((a.best().unwrap().contact_model - b.best().unwrap().contact_model).norm() < 1.0, "seed {seed}");
                let line = format!("{} candidates placed nowhere within {bound:.4} mm", b.lift_cut_by_bound);
                assert!(b.verdict().iter().any(|l| l.contains(&line)), "{:?}", b.verdict());
            } else {
                // Ended above it: what the bound cut is screened after all, so every model
                // fits at least as well as without one.
                undone += 1;
                for m in &b.models {
                    let free_error = a.model(&m.name).unwrap().error().unwrap_or(f64::INFINITY);
                    assert!(m.error().unwrap_or(f64::INFINITY) <= free_error, "{} seed {seed}", m.name);
                }
                assert!(
                    b.verdict().iter().any(|l| l.contains("so the candidates the bound cut were screened after all")),
                    "{:?}",
                    b.verdict()
                );
            }
        }
    }
    assert!(kept > 0 && undone > 0, "kept {kept}, undone {undone}");
}

#[test]
fn searches_by_contention_search_from_the_sites_only_the_models_near_the_best_fit_and_those_fit_at_least_as_well() {
    let db = meshes(&["mug", "teddy_bear", "bowl", "vase", "apple"]);
    let queries = |r: &tactus::recognition::Recognition| r.models.iter().map(|m| m.evaluations()).sum::<u64>();
    let (mut on_queries, mut off_queries, mut out_of_contention) = (0, 0, 0);
    for seed in [31u64, 32, 33] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (touch, _) = simulate_on_model(&db[1], ContactSpec::Random, &SimulateParams::default(), seed, &mut rng).unwrap();
        // One pass: no budget to lift, no wider pass, no alternative searches of the winner.
        let mut on = RecognizeParams::default();
        on.screen.budget = 0;
        on.screen.alternatives = 0;
        on.widen.ratio = 0.0;
        on.widen.scan_ratio = 0.0;
        on.widen.white_ratio = 0.0;
        assert_eq!(on.screen.contention, 2.0);
        let mut off = on;
        off.screen.contention = 0.0;
        let (a, b) = (recognize(&db, &touch, &off).unwrap(), recognize(&db, &touch, &on).unwrap());
        assert!(a.models.iter().flat_map(|m| &m.searches).all(|s| !s.from_screened && !s.contended), "seed {seed}");
        let best = b.best().unwrap().error;
        assert!(best <= a.best().unwrap().error, "seed {seed}");
        for m in &b.models {
            let Some(e) = m.error() else { continue };
            let free = a.model(&m.name).unwrap();
            if e <= 2.0 * best {
                // In contention: each candidate searched from its screened pose and then from
                // its site, the latter the search of every search from the site, step for
                // step; so the model fits at least as well.
                assert_eq!(m.searches.len(), 2 * free.searches.len(), "{} seed {seed}", m.name);
                for (pair, f) in m.searches.chunks(2).zip(&free.searches) {
                    let (quick, site) = (&pair[0], &pair[1]);
                    assert!(quick.from_screened && quick.contended && !site.from_screened && site.contended, "{} seed {seed}", m.name);
                    assert_eq!((quick.candidate_rank, site.candidate_rank), (f.candidate_rank, f.candidate_rank));
                    assert_eq!((&site.steps, &site.registration), (&f.steps, &f.registration), "{} seed {seed}", m.name);
                }
                assert!(e <= free.error().unwrap(), "{} seed {seed}: {e} against {:?}", m.name, free.error());
            } else {
                // Out of contention: the same candidates, each searched from its screened pose.
                out_of_contention += 1;
                let ranks = |r: &tactus::recognition::ModelResult| r.searches.iter().map(|s| s.candidate_rank).collect::<Vec<_>>();
                assert_eq!(ranks(m), ranks(free), "{} seed {seed}", m.name);
                assert!(m.searches.iter().all(|s| s.from_screened && !s.contended), "{} seed {seed}", m.name);
            }
        }
        on_queries += queries(&b);
        off_queries += queries(&a);
    }
    assert!(out_of_contention > 0, "every model was in contention");
    assert!(on_queries < off_queries, "{on_queries} against {off_queries}");
}

#[test]
fn capped_far_queries_give_the_uncapped_recognition_bit_for_bit_at_the_same_query_count() {
    let db = meshes(&["hammer", "teddy_bear", "mug"]);
    for seed in [51u64, 52] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (touch, _) =
            simulate_on_model(&db[(seed % 3) as usize], ContactSpec::Random, &SimulateParams::default(), seed, &mut rng).unwrap();
        // A trigger every fit exceeds: the budget is lifted, the wider pass and the scan run,
        // whose swept rotations put many points far off the surface.
        let mut capped = RecognizeParams::default();
        capped.widen.ratio = 1e-6;
        capped.widen.scan_ratio = 1e-6;
        capped.widen.white_ratio = 0.0;
        let mut uncapped = capped;
        uncapped.search.capped_queries = false;
        let a = recognize(&db, &touch, &capped).unwrap();
        let b = recognize(&db, &touch, &uncapped).unwrap();
        assert!(a.scanned && b.scanned && a.widened, "seed {seed}");
        assert_eq!(a.recognized, b.recognized, "seed {seed}");
        assert_eq!(a.confidence.to_bits(), b.confidence.to_bits(), "seed {seed}");
        for (x, y) in a.models.iter().zip(&b.models) {
            assert_eq!(x.name, y.name, "seed {seed}");
            assert_eq!(x.candidates, y.candidates, "{} seed {seed}", x.name);
            let bits = |v: &[f64]| v.iter().map(|s| s.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&x.screening), bits(&y.screening), "{} seed {seed}", x.name);
            assert_eq!(x.screened_poses, y.screened_poses, "{} seed {seed}", x.name);
            assert_eq!(x.error().map(f64::to_bits), y.error().map(f64::to_bits), "{} seed {seed}", x.name);
            assert_eq!(x.best().map(|r| r.contact_model), y.best().map(|r| r.contact_model), "{} seed {seed}", x.name);
            assert_eq!(x.confidence.to_bits(), y.confidence.to_bits(), "{} seed {seed}", x.name);
            // One query each, capped or not.
            assert_eq!(x.evaluations(), y.evaluations(), "{} seed {seed}", x.name);
        }
    }
}

/// The model → data motion of a simulated touch's truth, as the pose data → model.
fn truth_pose(truth: &tactus::touch::Truth) -> nalgebra::Isometry3<f64> {
    let r = nalgebra::Matrix3::from_fn(|i, j| truth.rotation[i][j]);
    let rotation = nalgebra::UnitQuaternion::from_matrix(&r);
    let t = nalgebra::Translation3::new(truth.translation[0], truth.translation[1], truth.translation[2]);
    (t * rotation).inverse()
}

#[test]
fn a_fit_whose_residuals_look_like_noise_spares_the_wider_passes_and_a_wrong_model_does_not() {
    use tactus::recognition::residuals::residual_whiteness;
    use tactus::touch::{EstimateParams, estimate_contact};
    let db = meshes(&["mug", "teddy_bear", "bowl"]);
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let (touch, truth) = simulate_on_model(&db[1], ContactSpec::Random, &SimulateParams::default(), 23, &mut rng).unwrap();
    // At the true pose the residuals are the simulated noise: white.
    let est = estimate_contact(&touch, &EstimateParams::default()).unwrap();
    let at_truth = residual_whiteness(&db[1], &est, &truth_pose(&truth)).unwrap();
    assert!((0.6..1.4).contains(&at_truth), "{at_truth}");
    // A trigger below every right fit (0.5 × the floor): by the ratio alone every pass runs.
    let mut white = RecognizeParams::default();
    white.widen.scan_ratio = 0.5;
    white.widen.ratio = 0.5;
    assert_eq!(white.widen.white_ratio, tactus::recognition::recognize::WHITE_RATIO, "on by default");
    let mut strict = white;
    strict.widen.white_ratio = 0.0;
    let by_ratio = recognize(&db, &touch, &strict).unwrap();
    assert!(by_ratio.scanned && by_ratio.widened);
    let spared = recognize(&db, &touch, &white).unwrap();
    assert!(!spared.scanned && !spared.widened && !spared.budget_lifted);
    assert_eq!(spared.recognized.as_deref(), Some("teddy_bear"));
    assert_eq!(by_ratio.recognized.as_deref(), Some("teddy_bear"));
    let winner = &spared.models[0];
    assert!(winner.whiteness.is_some_and(|w| w >= white.widen.white_min), "{:?}", winner.whiteness);
    assert!(winner.fit_ratio().is_some_and(|z| z > 0.5 && z <= 1.3));
    let fit = spared.verdict().into_iter().find(|l| l.starts_with("fit:")).unwrap();
    assert!(fit.contains("residuals look like the sensor's noise (whiteness") && spared.spared_by_whiteness, "{fit}");
    assert!(!by_ratio.spared_by_whiteness);
    // Only the winner's is measured.
    assert!(spared.models[1..].iter().all(|m| m.whiteness.is_none()));
    let contact = nalgebra::Point3::from(truth.contact_model);
    assert!((winner.best().unwrap().contact_model - contact).norm() < 1.0);
    // The touched model left out: the best wrong fit's residuals are a misfit, not noise, and
    // every pass runs as by the ratio alone.
    let others = [&db[0], &db[2]];
    let left_out = recognize(&others, &touch, &white).unwrap();
    assert!(left_out.scanned);
    let wrong = left_out.models[0].whiteness.unwrap();
    assert!(wrong < white.widen.white_min, "{wrong} for {}", left_out.models[0].name);
}
