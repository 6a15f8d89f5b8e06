//! Scanners' mesh formats: PLY (ascii, binary little and big endian) and STL (ascii and binary)
//! load to exactly the mesh the OBJ path gives, serve as models in a database, and malformed
//! files are refused with exit code 2 and one line naming the file and the problem.

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tactus::geometry::mesh::Mesh;
use tactus::recognition::simulate_on_model;
use tactus::recognition::{Model, ModelGeometry, TableParams};
use tactus::touch::simulate::{ContactSpec, SimulateParams};

use crate::support::{root, scratch, stderr, tactus, write};

/// A closed test mesh: the bundled sphere of radius 33 mm tessellated coarsely, its coordinates
/// rounded to `f32` so that every format (STL and PLY `float` hold `f32`) stores them exactly.
fn test_sphere() -> Mesh {
    let model = Model::load(&root().join("assets/models/sphere_r33.toml"), &TableParams::default()).unwrap();
    let ModelGeometry::ClosedForm(spec) = &model.geometry else { unreachable!("a closed form") };
    let (vs, ts) = tactus::geometry::tessellate::tessellate(spec.surface.as_ref(), &spec.domain, 24, 16);
    let vs = vs.into_iter().map(|p| p.map(|c| c as f32 as f64)).collect();
    Mesh::from_triangles(vs, ts).unwrap().0
}

/// PLY as ascii text; `coord` is the declared coordinate type, faces are any polygons.
fn ply_ascii(vertices: &[Point3<f64>], faces: &[Vec<u32>], coord: &str) -> String {
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment written by tactus tests\nelement vertex {}\nproperty {coord} x\nproperty {coord} y\nproperty {coord} z\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        vertices.len(),
        faces.len()
    );
    for p in vertices {
        s += &format!("{} {} {}\n", p.x, p.y, p.z);
    }
    for f in faces {
        s += &format!("{} {}\n", f.len(), f.iter().map(u32::to_string).collect::<Vec<_>>().join(" "));
    }
    s
}

/// Binary PLY, `float` or `double` coordinates, `uchar`/`uint` corner lists, either byte order.
fn ply_binary(vertices: &[Point3<f64>], triangles: &[[u32; 3]], big_endian: bool, double: bool) -> Vec<u8> {
    let coord = if double { "double" } else { "float" };
    let order = if big_endian { "binary_big_endian" } else { "binary_little_endian" };
    let mut b = format!(
        "ply\nformat {order} 1.0\nelement vertex {}\nproperty {coord} x\nproperty {coord} y\nproperty {coord} z\n\
         element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
        vertices.len(),
        triangles.len()
    )
    .into_bytes();
    for p in vertices {
        for c in [p.x, p.y, p.z] {
            match (double, big_endian) {
                (true, true) => b.extend(c.to_be_bytes()),
                (true, false) => b.extend(c.to_le_bytes()),
                (false, true) => b.extend((c as f32).to_be_bytes()),
                (false, false) => b.extend((c as f32).to_le_bytes()),
            }
        }
    }
    for t in triangles {
        b.push(3);
        for i in t {
            b.extend(if big_endian { i.to_be_bytes() } else { i.to_le_bytes() });
        }
    }
    b
}

/// Ascii STL, one facet per triangle.
fn stl_ascii(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> String {
    let mut s = String::from("solid test sphere\n");
    for t in triangles {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for &i in t {
            let p = vertices[i as usize];
            s += &format!("      vertex {} {} {}\n", p.x as f32, p.y as f32, p.z as f32);
        }
        s += "    endloop\n  endfacet\n";
    }
    s + "endsolid test sphere\n"
}

/// Binary STL with the given start of the 80-byte header and the given triangle count.
fn stl_binary(vertices: &[Point3<f64>], triangles: &[[u32; 3]], header: &[u8], count: u32) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b[..header.len()].copy_from_slice(header);
    b.extend(count.to_le_bytes());
    for t in triangles {
        b.extend([0u8; 12]);
        for &i in t {
            let p = vertices[i as usize];
            for c in [p.x, p.y, p.z] {
                b.extend((c as f32).to_le_bytes());
            }
        }
        b.extend([0u8; 2]);
    }
    b
}

fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn ply_and_stl_in_every_encoding_load_exactly_the_mesh_obj_gives() {
    let dir = scratch("formats-same");
    let sphere = test_sphere();
    let obj = dir.join("sphere.obj");
    sphere.write_obj(&obj).unwrap();
    let (reference, _) = Mesh::load(&obj).unwrap();
    assert!(reference.n_vertices() > 300 && reference.n_triangles() > 600, "{reference:?}");
    let (v, t) = (&reference.vertices().to_vec(), &reference.triangles().to_vec());
    let faces: Vec<Vec<u32>> = t.iter().map(|f| f.to_vec()).collect();

    let mut via_crate = Vec::new();
    let facets: Vec<stl_io::Triangle> = t
        .iter()
        .map(|f| stl_io::Triangle {
            normal: stl_io::Normal::new([0.0; 3]),
            vertices: f.map(|i| stl_io::Vertex::new(v[i as usize].coords.map(|c| c as f32).into())),
        })
        .collect();
    stl_io::write_stl(&mut via_crate, facets.iter()).unwrap();

    let files = [
        put(&dir, "ascii.ply", ply_ascii(v, &faces, "float").as_bytes()),
        put(&dir, "ascii-double.PLY", ply_ascii(v, &faces, "double").as_bytes()),
        put(&dir, "le.ply", &ply_binary(v, t, false, false)),
        put(&dir, "be.ply", &ply_binary(v, t, true, false)),
        put(&dir, "be-double.ply", &ply_binary(v, t, true, true)),
        put(&dir, "ascii.stl", stl_ascii(v, t).as_bytes()),
        put(&dir, "binary.stl", &stl_binary(v, t, b"binary STL", t.len() as u32)),
        put(&dir, "solid-binary.Stl", &stl_binary(v, t, b"solid sphere (binary, though)", t.len() as u32)),
        put(&dir, "stl_io.stl", &via_crate),
    ];
    for f in &files {
        let (mesh, warnings) = Mesh::load(f).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(mesh.vertices(), reference.vertices(), "{}", f.display());
        assert_eq!(mesh.triangles(), reference.triangles(), "{}", f.display());
        assert!(warnings.is_empty(), "{}: {warnings:?}", f.display());
    }
}

#[test]
fn ply_polygons_are_fanned_like_obj_polygons() {
    let dir = scratch("formats-polygons");
    // A unit cube of quads, integer coordinates, a colour to skip, the `vertex_index` spelling.
    let corners = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]];
    let quads: [[u32; 4]; 6] = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]];
    let mut obj = String::new();
    let mut ply = String::from(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty int x\nproperty int y\nproperty int z\nproperty uchar red\n\
         element face 6\nproperty list uchar int vertex_index\nend_header\n",
    );
    for c in corners {
        obj += &format!("v {} {} {}\n", c[0], c[1], c[2]);
        ply += &format!("{} {} {} 200\n", c[0], c[1], c[2]);
    }
    for q in quads {
        obj += &format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1);
        ply += &format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]);
    }
    let (from_obj, _) = Mesh::load(&write(&dir, "cube.obj", &obj)).unwrap();
    let (from_ply, _) = Mesh::load(&write(&dir, "cube.ply", &ply)).unwrap();
    assert_eq!(from_ply.n_triangles(), 12);
    assert_eq!(from_ply.vertices(), from_obj.vertices());
    assert_eq!(from_ply.triangles(), from_obj.triangles());
    assert!((0..12).all(|f| (0..3).all(|e| from_ply.face_neighbour(f, e).is_some())), "the cube is closed");
}

#[test]
fn recognize_takes_ply_and_stl_models_from_a_folder() {
    let dir = scratch("formats-recognize");
    let db_dir = dir.join("db");
    std::fs::create_dir_all(&db_dir).unwrap();
    let meshes = root().join("assets/meshes");
    let (hammer, _) = Mesh::load(&meshes.join("hammer.obj")).unwrap();
    let (bear, _) = Mesh::load(&meshes.join("teddy_bear.obj")).unwrap();
    // Doubles keep the hammer exactly as bundled; STL rounds the bear to f32.
    let ply = put(&db_dir, "hammer.ply", &ply_binary(&hammer.vertices().to_vec(), &hammer.triangles().to_vec(), false, true));
    put(&db_dir, "teddy_bear.stl", &stl_binary(&bear.vertices().to_vec(), &bear.triangles().to_vec(), b"", bear.n_triangles() as u32));
    std::fs::copy(meshes.join("toy_turtle.obj"), db_dir.join("toy_turtle.obj")).unwrap();
    std::fs::write(db_dir.join("notes.txt"), "not a model").unwrap();

    let model = Model::load(&ply, &TableParams::default()).unwrap();
    let ModelGeometry::Mesh(loaded) = &model.geometry else { panic!("a .ply model is a mesh") };
    assert_eq!(loaded.vertices(), hammer.vertices());
    let mut rng = ChaCha8Rng::seed_from_u64(40);
    let (touch, _) = simulate_on_model(&model, ContactSpec::Random, &SimulateParams::default(), 40, &mut rng).unwrap();
    let touch_path = dir.join("touch.json");
    touch.write(&touch_path).unwrap();

    let o = tactus(&["recognize", "--models", db_dir.to_str().unwrap(), "--touch", touch_path.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let line = String::from_utf8_lossy(&o.stdout);
    let json: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    let mut names: Vec<&str> = json["models"].as_array().unwrap().iter().map(|m| m["name"].as_str().unwrap()).collect();
    names.sort();
    assert_eq!(names, ["hammer", "teddy_bear", "toy_turtle"], "the folder scan takes .ply, .stl and .obj");
    assert_eq!(json["recognized"], "hammer", "{json}");
    assert!(!stderr(&o).contains("merged"), "STL's repeated corners are no news: {}", stderr(&o));
}

/// Runs `tactus tables --models FILE` on the bytes and checks the one-line refusal.
fn refused(name: &str, bytes: &[u8], needles: &[&str]) {
    let dir = scratch(&format!("formats-bad-{name}"));
    let p = put(&dir, name, bytes);
    let o = tactus(&["tables", "--models", p.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{name}: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{name}: expected one line, got {err:?}");
    assert!(lines[0].contains(p.to_str().unwrap()), "{name}: the message does not name the file: {}", lines[0]);
    for needle in needles {
        assert!(lines[0].contains(needle), "{name}: expected `{needle}` in: {}", lines[0]);
    }
    assert!(!err.contains("panicked"), "{name}: {err}");
}

fn tetrahedron() -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let v = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]].map(Point3::from).to_vec();
    (v, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
}

#[test]
fn a_truncated_binary_ply_is_refused_naming_the_element_and_offset() {
    let (v, t) = tetrahedron();
    let good = ply_binary(&v, &t, false, false);
    let header_len = good.len() - 4 * 12 - 4 * 13;
    // Cut inside vertex 2 (each vertex is 12 bytes).
    refused("cut.ply", &good[..header_len + 2 * 12 + 5], &["truncated", "inside `vertex` 2 of 4", &format!("byte {}", header_len + 24)]);
    refused("cut-face.ply", &good[..good.len() - 1], &["truncated", "inside `face` 3 of 4"]);
}

#[test]
fn a_ply_face_with_a_bad_index_is_refused_naming_the_face() {
    let (v, _) = tetrahedron();
    let faces = vec![vec![0, 2, 1], vec![0, 1, 3], vec![0, 3, 2], vec![1, 2, 9]];
    refused(
        "bad-index.ply",
        ply_ascii(&v, &faces, "float").as_bytes(),
        &["face 3 (line 18) references vertex 9 but the file has 4 vertices"],
    );
    // A header that counts too few vertices: the next vertex line is read as a face, and the
    // message says what is wrong with it in words.
    let fractional: Vec<Point3<f64>> = v.iter().map(|p| Point3::new(p.x + 0.25, p.y + 0.5, p.z + 0.75)).collect();
    let short = ply_ascii(&fractional, &faces, "float").replace("element vertex 4", "element vertex 3");
    refused(
        "short-count.ply",
        short.as_bytes(),
        &["`face` 0 (line 14)", "is not an integer, as the header's `face` properties ask", "does the header count an element short"],
    );
    let (v, mut t) = tetrahedron();
    t[1] = [0, 1, 4];
    refused("bad-index-be.ply", &ply_binary(&v, &t, true, false), &["face 1 (byte ", "references vertex 4 but the file has 4 vertices"]);
}

#[test]
fn a_ply_without_vertices_or_coordinates_is_refused() {
    let (v, t) = tetrahedron();
    let faces: Vec<Vec<u32>> = t.iter().map(|f| f.to_vec()).collect();
    let text = ply_ascii(&v, &faces, "float");
    let no_vertex = text.replace("element vertex 4\nproperty float x\nproperty float y\nproperty float z\n", "");
    let no_vertex = no_vertex.replace("0 0 0\n10 0 0\n0 10 0\n0 0 10\n", "");
    refused("no-vertex.ply", no_vertex.as_bytes(), &["declares no `vertex` element", "it declares: face"]);
    refused("no-z.ply", text.replace("property float z\n", "").as_bytes(), &["`vertex` has no `z` property"]);
    refused(
        "inf.ply",
        text.replace("10 0 0\n", "10 -1e999 0\n").as_bytes(),
        &["vertex 1 (line 12) has a non-finite coordinate (10, -inf, 0)"],
    );
    refused("nan.ply", text.replace("10 0 0\n", "10 nan 0\n").as_bytes(), &["`vertex` 1 (line 12): Couldn't parse element line"]);
}

#[test]
fn a_binary_stl_whose_count_disagrees_with_its_size_is_refused() {
    let (v, t) = tetrahedron();
    refused("count.stl", &stl_binary(&v, &t, b"solid tetra", 5), &["the header says 5 triangles", "= 334 bytes", "the file has 284 bytes"]);
    // A header claiming four billion triangles is refused from the size alone.
    refused("huge.stl", &stl_binary(&v, &t, b"", u32::MAX), &["the header says 4294967295 triangles"]);
    let mut cut = stl_binary(&v, &t, b"", 4);
    cut.truncate(cut.len() - 10);
    refused("cut.stl", &cut, &["the header says 4 triangles", "the file has 274 bytes"]);
}

#[test]
fn empty_and_garbage_ply_and_stl_files_are_refused() {
    refused("empty.ply", b"", &["the file is empty"]);
    refused("empty.stl", b"", &["the file is empty"]);
    let garbage: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    refused("garbage.ply", &garbage, &["not a PLY file"]);
    refused("garbage.stl", &garbage, &["binary STL: the header says", "the file has 4096 bytes"]);
    refused("short.stl", b"\x01\x02\x03", &["not an STL file", "3 bytes"]);
    refused("header-only.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n", &["cannot read the PLY header", "end_header"]);
    refused("broken.stl", b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n", &["ascii STL, facet 0"]);
}
