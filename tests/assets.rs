//! The bundled meshes are what `tactus assets generate` writes, byte for byte.

use crate::support::{root, scratch, stderr, tactus};

#[test]
fn assets_generate_writes_the_bundled_meshes_byte_for_byte() {
    let out = scratch("assets-generate").join("meshes");
    let _ = std::fs::remove_dir_all(&out);
    let o = tactus(&["assets", "generate", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let names = |dir: &std::path::Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".obj"))
            .collect();
        v.sort();
        v
    };
    let bundled = root().join("assets/meshes");
    assert_eq!(names(&out), names(&bundled), "generated and bundled mesh files differ in name");
    assert_eq!(names(&bundled).len(), tactus::bundled_assets::bundled_model_names().len());
    for name in names(&bundled) {
        let (a, b) = (std::fs::read(out.join(&name)).unwrap(), std::fs::read(bundled.join(&name)).unwrap());
        if a != b {
            let line = a.split(|&c| c == b'\n').zip(b.split(|&c| c == b'\n')).position(|(x, y)| x != y);
            panic!("{name}: generated {} bytes, bundled {}; first differing line {:?}", a.len(), b.len(), line.map(|l| l + 1));
        }
    }
}
