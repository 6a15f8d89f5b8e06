//! The method's closed-form simulation study, reproduced: every run recognized, localization
//! well below the curve spacing, and the real objects' error matrix minimal on its diagonal.

use tactus::recognition::TableParams;
use tactus::recognition::model::load_models;

use crate::support::root;

#[test]
fn the_closed_form_study_recognizes_40_of_40_and_localizes_below_the_spacing() {
    let dir = root().join("assets/models");
    let names = |ns: &[&str]| ns.iter().map(|n| dir.join(format!("{n}.toml"))).collect::<Vec<_>>();
    let sim =
        load_models(&names(&["ellipsoid", "elliptic_paraboloid", "monkey_saddle", "crossed_trough"]), &TableParams::default(), &|_| {})
            .unwrap();
    let real = load_models(&names(&["cylinder_d50", "cylinder_d94", "elliptic_cylinder", "sphere_r33"]), &TableParams::default(), &|_| {})
        .unwrap();
    let study = tactus::experiment::closed_form_study(&sim, &real, &tactus::cli::experiment::closed_form_params(), 2012).unwrap();
    assert_eq!((study.recognized, study.runs), (40, 40), "{}", study.markdown);
    let spacing = tactus::experiment::simulation_sampling().spacing_mm;
    assert!(study.mean_localization < 0.5 * spacing, "mean localization {} vs spacing {spacing}", study.mean_localization);
    assert!(study.real_diagonal, "{}", study.markdown);
}
