//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use tactus::recognition::{Model, TableParams};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A bundled closed-form model by name.
/// The bundled meshes `assets/meshes/NAME.obj` loaded as models, with the default tables.
pub fn meshes(names: &[&str]) -> Vec<Model> {
    let files: Vec<_> = names.iter().map(|n| root().join(format!("assets/meshes/{n}.obj"))).collect();
    tactus::recognition::model::load_models(&files, &TableParams::default(), &|_| {}).unwrap()
}

pub fn closed_form(name: &str) -> Model {
    Model::load(&root().join("assets/models").join(format!("{name}.toml")), &TableParams::default()).expect("bundled model loads")
}

/// Runs the `tactus` binary (the table cache in this process's scratch folder).
pub fn tactus(args: &[&str]) -> Output {
    tactus_with_cache(args, &scratch("cache"))
}

/// Runs the `tactus` binary with its table cache in `cache`.
pub fn tactus_with_cache(args: &[&str], cache: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tactus")).args(args).env("TACTUS_CACHE_DIR", cache).output().expect("binary runs")
}

/// A scratch folder for one test: `tactus-tests/PID/name` in the temporary folder; the first
/// call of a run removes the folders of earlier runs whose process is gone
/// ([`tactus::io::test_scratch_in`]).
pub fn scratch(name: &str) -> PathBuf {
    tactus::io::test_scratch_in("tactus-tests", name)
}

/// Writes `text` to `dir/name` and returns the path.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write test file");
    p
}

/// Stdout as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small valid touch: three straight-ish curves of 7 points crossing at the origin.
pub fn good_touch_json() -> String {
    let curve = |dx: f64, dy: f64| -> String {
        let pts: Vec<String> = (-3..=3).map(|i| format!("[{}, {}, {}]", dx * i as f64, dy * i as f64, 0.01 * (i * i) as f64)).collect();
        format!("[{}]", pts.join(", "))
    };
    format!(
        r#"{{"format": "tactus.touch.v1", "units": "mm", "curves": [{}, {}, {}]}}"#,
        curve(1.0, 0.0),
        curve(0.5, 0.866),
        curve(-0.5, 0.866)
    )
}

/// Writes a tessellated sphere of `radius_mm` (90 × 60 quads, about 5 400 vertices, all on the
/// sphere) as `dir/name` and returns the path.
pub fn ball_obj(dir: &Path, name: &str, radius_mm: f64) -> PathBuf {
    let spec =
        tactus::geometry::surfaces::parse_model_text(Path::new("ball.toml"), &format!("family = \"sphere\"\nradius = {radius_mm}\n"))
            .expect("a sphere model");
    let (vs, ts) = tactus::geometry::tessellate::tessellate(spec.surface.as_ref(), &spec.domain, 90, 60);
    let (mesh, _) = tactus::geometry::mesh::Mesh::from_triangles(vs, ts).expect("a tessellated sphere is a mesh");
    let obj = dir.join(name);
    mesh.write_obj(&obj).expect("write the OBJ");
    obj
}
