//! # tactus — recognizing an object by touch
//!
//! A robot finger drags across an object along three curves that cross at one point. From those
//! few dozen contact points tactus tells which model of a database was touched, where, and in
//! what pose, by the method of Ibrayev and Jia (IEEE T-ASE 9(3), 2012):
//!
//! 1. [`touch::estimate_contact`]: principal curvatures where the curves cross;
//! 2. [`recognition::LookupTable::lookup`]: candidate sites of similar curvature per model;
//! 3. [`recognition::LocalSearch`]: registration of the curves onto the model from each
//!    candidate, step by step, recorded as a [`trace::SearchTrace`];
//! 4. [`recognition::recognize`]: the model with the smallest registration error wins.
//!
//! The core (`geometry`, `touch`, `recognition`, `trace`) knows nothing of who watches; the
//! workbench (`app`), the Rerun logger (`rerun_log`) and the command line (`cli`) are its
//! clients.
//!
//! # Example
//! ```
//! use std::path::Path;
//! use tactus::geometry::surfaces::parse_model_text;
//! use tactus::recognition::{Model, ModelGeometry, RecognizeParams, recognize, model::closed_form_table};
//! use tactus::touch::simulate::{SimulateParams, closed_form_sections, finish_touch};
//! use rand::SeedableRng;
//!
//! let spec = parse_model_text(Path::new("sphere.toml"), "family = \"sphere\"\nradius = 33.0\n").unwrap();
//! let table = closed_form_table(&spec);
//! let model = Model { name: "sphere".into(), path: "sphere.toml".into(), geometry: ModelGeometry::ClosedForm(spec),
//!                     table, table_secs: 0.0, table_from_cache: false,
//!                     mesh_from_cache: false, warnings: vec![] };
//! let ModelGeometry::ClosedForm(spec) = &model.geometry else { unreachable!() };
//! let p = spec.surface.point(0.3, 0.2);
//! let params = SimulateParams { n_points: 21, spacing_mm: 1.2, noise_mm: 0.0, ..Default::default() };
//! let curves = closed_form_sections(spec.surface.as_ref(), &p, &nalgebra::Vector3::z(), &params).unwrap();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let n = spec.surface.normal_at(&p).unwrap();
//! let (touch, _truth) = finish_touch("sphere", &curves, &p, &n, &params, 1, &mut rng);
//! let result = recognize(std::slice::from_ref(&model), &touch, &RecognizeParams::default()).unwrap();
//! assert_eq!(result.recognized.as_deref(), Some("sphere"));
//! assert!(result.best().unwrap().error < 0.01);
//! ```

pub mod app;
pub mod bundled_assets;
pub mod calibration;
pub mod cli;
pub mod colour;
pub mod experiment;
pub mod fuzz;
pub mod geometry;
pub mod io;
pub mod recognition;
#[cfg(feature = "rerun")]
pub mod rerun_log;
#[cfg(not(feature = "rerun"))]
#[path = "rerun_log_off.rs"]
pub mod rerun_log;
pub mod touch;
pub mod trace;
