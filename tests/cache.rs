//! The model cache of meshes, through `tactus tables`: a cached table is read back as
//! stored, and a changed mesh, a stale hash, an older format version, a foreign or a truncated
//! file each lead to a fresh table (with a warning when a cache file was there but unusable);
//! the built mesh stored beside it gives the same recognition as a parse, and a bad copy of it
//! is parsed again with a warning.

use std::path::{Path, PathBuf};
use std::process::Output;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use tactus::geometry::near_grid::NearGrid;
use tactus::recognition::cache::TABLE_FORMAT_VERSION;
use tactus::recognition::table::{LookupTable, TableEntry};
use tactus::trace::Site;

use crate::support::{ball_obj, good_touch_json, scratch, stderr, stdout, tactus_with_cache, write};

/// The cache file's layout (`src/recognition/cache.rs`), to read and craft cache files: a
/// postcard header (magic, version), the xxh3-128 of the payload (16 bytes, little-endian), the
/// postcard payload (content hash, the table's entries as one byte string of 105-byte records,
/// the mesh's nearest-vertex grid).
struct CacheFile {
    magic: String,
    version: u32,
    hash: [u8; 32],
    table: LookupTable,
    grid: Option<NearGrid>,
}

#[derive(Serialize, Deserialize)]
struct Header {
    magic: String,
    version: u32,
}

#[derive(Serialize, Deserialize)]
struct Payload {
    hash: [u8; 32],
    /// A postcard byte string and a sequence of bytes are the same on the wire.
    entries: Vec<u8>,
    grid: Option<NearGrid>,
}

/// The entries of the documented records: a site tag (0: two f64 `u, v`; 1: a u32 vertex and
/// 12 zero bytes), then the point, the normal, `k1`, `k2` and `dir1`, little-endian f64.
fn entries_of(records: &[u8]) -> LookupTable {
    assert_eq!(records.len() % 105, 0);
    let f = |r: &[u8], at: usize| f64::from_le_bytes(r[at..at + 8].try_into().unwrap());
    let entries = records
        .chunks_exact(105)
        .map(|r| {
            let site = match r[0] {
                0 => Site::Uv { u: f(r, 1), v: f(r, 9) },
                1 => Site::Vertex(u32::from_le_bytes(r[1..5].try_into().unwrap())),
                t => panic!("site tag {t}"),
            };
            let n = |k: usize| f(r, 17 + 8 * k);
            TableEntry {
                site,
                point: Point3::new(n(0), n(1), n(2)),
                normal: Vector3::new(n(3), n(4), n(5)),
                k1: n(6),
                k2: n(7),
                dir1: Vector3::new(n(8), n(9), n(10)),
            }
        })
        .collect();
    LookupTable::new(entries)
}

/// The records of `table` ([`entries_of`]).
fn records(table: &LookupTable) -> Vec<u8> {
    let mut out = Vec::new();
    for e in &table.entries {
        match e.site {
            Site::Uv { u, v } => {
                out.push(0);
                out.extend_from_slice(&u.to_le_bytes());
                out.extend_from_slice(&v.to_le_bytes());
            }
            Site::Vertex(i) => {
                out.push(1);
                out.extend_from_slice(&i.to_le_bytes());
                out.extend_from_slice(&[0; 12]);
            }
        }
        for x in [e.point.x, e.point.y, e.point.z, e.normal.x, e.normal.y, e.normal.z, e.k1, e.k2, e.dir1.x, e.dir1.y, e.dir1.z] {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    out
}

/// `tactus tables --models obj` with the cache in `cache`.
fn tables(obj: &Path, cache: &Path) -> Output {
    let o = tactus_with_cache(&["tables", "--models", obj.to_str().unwrap()], cache);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    o
}

/// The `(entries, source)` columns of model `name` in the output of `tactus tables`.
fn row(o: &Output, name: &str) -> (usize, String) {
    let out = stdout(o);
    let line = out.lines().find(|l| l.split_whitespace().next() == Some(name)).unwrap_or_else(|| panic!("no row for {name} in:\n{out}"));
    let cols: Vec<&str> = line.split_whitespace().collect();
    (cols[2].parse().unwrap(), cols[4].to_string())
}

/// The cache files in `cache`, sorted.
fn cache_files(cache: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(cache)
        .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "table")).collect())
        .unwrap_or_default();
    v.sort();
    v
}

fn read_cache(path: &Path) -> CacheFile {
    let bytes = std::fs::read(path).unwrap();
    let (header, rest): (Header, &[u8]) = postcard::take_from_bytes(&bytes).expect("the header decodes with the documented layout");
    let (checksum, payload) = rest.split_at(16);
    assert_eq!(checksum, xxhash_rust::xxh3::xxh3_128(payload).to_le_bytes(), "the stored checksum is the payload's xxh3-128");
    let p: Payload = postcard::from_bytes(payload).expect("the payload decodes with the documented layout");
    let table = entries_of(&p.entries);
    assert_eq!(records(&table), p.entries, "the records read back as written");
    CacheFile { magic: header.magic, version: header.version, hash: p.hash, table, grid: p.grid }
}

/// Writes a crafted cache file with a valid checksum, so that only the field changed is wrong.
fn write_cache(path: &Path, file: &CacheFile) {
    let payload = postcard::to_stdvec(&Payload { hash: file.hash, entries: records(&file.table), grid: file.grid.clone() }).unwrap();
    let mut bytes = postcard::to_stdvec(&Header { magic: file.magic.clone(), version: file.version }).unwrap();
    bytes.extend_from_slice(&xxhash_rust::xxh3::xxh3_128(&payload).to_le_bytes());
    bytes.extend_from_slice(&payload);
    std::fs::write(path, bytes).unwrap();
}

/// A mesh whose table was built and cached once: (mesh, cache folder, the cache file).
fn cached_ball(test: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch(&format!("cache-{test}"));
    let cache = dir.join("cache");
    let _ = std::fs::remove_dir_all(&cache);
    let obj = ball_obj(&dir, "ball.obj", 33.0);
    let first = tables(&obj, &cache);
    assert_eq!(row(&first, "ball").1, "built");
    let files = cache_files(&cache);
    assert_eq!(files.len(), 1, "one cache file after the first build: {files:?}");
    (obj, cache, files[0].clone())
}

#[test]
fn a_cached_table_is_read_back_as_stored_not_rebuilt() {
    let (obj, cache, file) = cached_ball("read-back");
    let mut stored = read_cache(&file);
    assert_eq!(stored.version, TABLE_FORMAT_VERSION);
    let n = stored.table.entries.len();
    assert!(n > 100, "only {n} entries");
    // Keep 7 entries under a valid header: a run that says "cache" must show those 7.
    stored.table.entries.truncate(7);
    write_cache(&file, &stored);
    let o = tables(&obj, &cache);
    assert_eq!(row(&o, "ball"), (7, "cache".to_string()), "{}", stdout(&o));
    assert!(!stderr(&o).contains("warning"), "a valid cache file gave a warning: {}", stderr(&o));
}

#[test]
fn the_cache_keeps_the_meshs_nearest_vertex_grid_and_a_grid_that_does_not_fit_is_rebuilt() {
    let (obj, cache, file) = cached_ball("grid");
    let stored = read_cache(&file);
    let grid = stored.grid.clone().expect("a mesh's cache file holds its nearest-vertex grid");
    let (cells, candidates) = grid.counts();
    assert!(cells > 1000 && candidates >= cells, "{cells} cells, {candidates} candidates");
    // A grid naming a vertex the mesh does not have is refused, and the file rebuilt.
    let mut bad = stored;
    let mut g = grid;
    g.corrupt_first_candidate_for_tests(u32::MAX - 1);
    bad.grid = Some(g);
    write_cache(&file, &bad);
    let o = tables(&obj, &cache);
    let err = stderr(&o);
    assert!(err.contains("rebuilt") && err.contains("nearest-vertex grid: a candidate vertex beyond the mesh's"), "{err}");
    assert_eq!(row(&o, "ball").1, "built");
    assert_eq!(read_cache(&file).grid.map(|g| g.counts()), Some((cells, candidates)), "the rebuilt file holds the grid again");
    // A cache file of this version without a grid is rebuilt too.
    let mut none = read_cache(&file);
    none.grid = None;
    write_cache(&file, &none);
    let err = stderr(&tables(&obj, &cache));
    assert!(err.contains("no nearest-vertex grid stored with the table"), "{err}");
}

#[test]
fn a_mesh_changed_under_the_same_name_gets_a_fresh_table_not_the_cached_one() {
    let (obj, cache, old_file) = cached_ball("changed-mesh");
    let again = tables(&obj, &cache);
    assert_eq!(row(&again, "ball").1, "cache");
    // Same file name, another sphere: radius 20 instead of 33.
    ball_obj(obj.parent().unwrap(), "ball.obj", 20.0);
    let o = tables(&obj, &cache);
    assert_eq!(row(&o, "ball").1, "built", "{}", stdout(&o));
    let files = cache_files(&cache);
    assert_eq!(files.len(), 2, "the new mesh has its own cache file: {files:?}");
    let new_file = files.iter().find(|f| **f != old_file).unwrap();
    // The fresh table is the new sphere's: its sites lie at 20 mm and its curvature is 1/20.
    let table = read_cache(new_file).table;
    assert!(!table.entries.is_empty());
    for e in &table.entries {
        assert!((e.point.coords.norm() - 20.0).abs() < 1e-3, "entry at radius {} on the 20 mm sphere", e.point.coords.norm());
    }
    let mean_k1 = table.entries.iter().map(|e| e.k1).sum::<f64>() / table.entries.len() as f64;
    assert!((mean_k1 * 20.0 - 1.0).abs() < 0.05, "mean k1 {mean_k1} on the 20 mm sphere, expected 0.05");
    // And the next run reads it back.
    assert_eq!(row(&tables(&obj, &cache), "ball").1, "cache");
}

#[test]
fn a_cache_file_with_a_stale_hash_is_rebuilt_with_a_warning() {
    let (obj, cache, file) = cached_ball("stale-hash");
    let original = std::fs::read(&file).unwrap();
    let mut stored = read_cache(&file);
    // The file name carries the first 8 bytes of the hash; change one it does not.
    stored.hash[31] ^= 0xff;
    stored.table.entries.truncate(7);
    write_cache(&file, &stored);
    let o = tables(&obj, &cache);
    let err = stderr(&o);
    assert!(err.contains(file.to_str().unwrap()) && err.contains("rebuilt") && err.contains("stale"), "no stale-hash warning: {err}");
    let (entries, source) = row(&o, "ball");
    assert_eq!(source, "built");
    assert!(entries > 100, "the stale table's 7 entries were used");
    assert_eq!(std::fs::read(&file).unwrap(), original, "the rebuilt cache file is not the one a fresh build writes");
    assert_eq!(row(&tables(&obj, &cache), "ball").1, "cache");
}

#[test]
fn a_cache_file_of_an_older_format_version_is_rebuilt_with_a_warning() {
    let (obj, cache, file) = cached_ball("old-version");
    let mut stored = read_cache(&file);
    // Format 5 is still read (its grid converted): 4 is the newest that is not.
    stored.version = 4;
    stored.table.entries.truncate(7);
    write_cache(&file, &stored);
    let o = tables(&obj, &cache);
    let err = stderr(&o);
    let expected = format!("format version 4 (this build writes {TABLE_FORMAT_VERSION})");
    assert!(err.contains(file.to_str().unwrap()) && err.contains("rebuilt") && err.contains(&expected), "expected `{expected}` in: {err}");
    let (entries, source) = row(&o, "ball");
    assert_eq!(source, "built");
    assert!(entries > 100, "the old version's 7 entries were used");
    assert_eq!(read_cache(&file).version, TABLE_FORMAT_VERSION, "the cache file was not rewritten in the current version");
    assert_eq!(row(&tables(&obj, &cache), "ball").1, "cache");
}

#[test]
fn a_foreign_cache_file_is_rebuilt_with_a_warning() {
    let (obj, cache, file) = cached_ball("foreign");
    let mut stored = read_cache(&file);
    stored.magic = "other-tool".into();
    write_cache(&file, &stored);
    let o = tables(&obj, &cache);
    assert!(stderr(&o).contains("not a tactus table"), "{}", stderr(&o));
    assert_eq!(row(&o, "ball").1, "built");
    assert_eq!(read_cache(&file).magic, "tactus-table");
}

#[test]
fn a_truncated_table_cache_is_rebuilt_with_a_warning() {
    let (obj, cache, file) = cached_ball("truncated");
    let second = tables(&obj, &cache);
    assert_eq!(row(&second, "ball").1, "cache", "second run did not use the cache");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let third = tables(&obj, &cache);
    let err = stderr(&third);
    assert!(err.contains("rebuilt") && err.contains("corrupt"), "no warning: {err}");
    assert_eq!(row(&third, "ball").1, "built");
    assert_eq!(std::fs::read(&file).unwrap(), bytes, "the rebuilt cache differs from the first build's");
}

/// The files in `cache` with extension `ext`, sorted.
fn files_with(cache: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(cache)
        .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == ext)).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// The `mesh` column of model `name` in the output of `tactus tables`: where its mesh came from.
fn mesh_source(o: &Output, name: &str) -> String {
    let out = stdout(o);
    let line = out.lines().find(|l| l.split_whitespace().next() == Some(name)).unwrap_or_else(|| panic!("no row for {name} in:\n{out}"));
    line.split_whitespace().nth(5).unwrap_or_default().to_string()
}

/// `tactus recognize --json` of one touch against `obj`, without its timings.
fn recognition(obj: &Path, touch: &Path, cache: &Path) -> serde_json::Value {
    let o = tactus_with_cache(&["recognize", "--models", obj.to_str().unwrap(), "--touch", touch.to_str().unwrap(), "--json"], cache);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    fn untimed(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.retain(|k, _| !k.ends_with("secs") && k != "seconds");
                m.values_mut().for_each(untimed);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(untimed),
            _ => {}
        }
    }
    let mut v: serde_json::Value = serde_json::from_str(stdout(&o).lines().next().expect("one line")).unwrap();
    untimed(&mut v);
    v
}

#[test]
fn the_built_mesh_is_stored_beside_its_table_and_recognizes_as_the_parsed_one() {
    let (obj, cache, _) = cached_ball("mesh-copy");
    let stored = files_with(&cache, "mesh");
    assert_eq!(stored.len(), 1, "one stored mesh after the first load: {stored:?}");
    assert_eq!(mesh_source(&tables(&obj, &cache), "ball"), "stored");
    let touch = write(&scratch("cache-mesh-copy"), "touch.json", &good_touch_json());
    // From both cache files, then with the stored mesh gone (parsed again and stored again).
    let warm = recognition(&obj, &touch, &cache);
    let bytes = std::fs::read(&stored[0]).unwrap();
    std::fs::remove_file(&stored[0]).unwrap();
    let parsed = recognition(&obj, &touch, &cache);
    assert_eq!(warm, parsed, "the stored mesh and the parsed one answer differently");
    assert_eq!(std::fs::read(&stored[0]).unwrap(), bytes, "the parse stored the same bytes again");

    // A corrupt copy: a warning naming it, the same answer, and a good copy in its place.
    let mut bad = bytes.clone();
    let at = bad.len() - 100;
    bad[at] ^= 0x10;
    std::fs::write(&stored[0], &bad).unwrap();
    let o = tables(&obj, &cache);
    assert_eq!(mesh_source(&o, "ball"), "parsed");
    let err = stderr(&o);
    let name = stored[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(err.contains(&name) && err.contains("cached mesh ignored and rebuilt: payload checksum mismatch"), "{err}");
    assert_eq!(std::fs::read(&stored[0]).unwrap(), bytes);
    std::fs::write(&stored[0], &bad).unwrap();
    assert_eq!(recognition(&obj, &touch, &cache), warm);

    // An edited file is parsed again and stored under a new key; a comment leaves the mesh,
    // so its table still comes from the cache.
    let mut text = std::fs::read_to_string(&obj).unwrap();
    text.push_str("# edited\n");
    std::fs::write(&obj, text).unwrap();
    let o = tables(&obj, &cache);
    assert_eq!(row(&o, "ball").1, "cache");
    assert_eq!(files_with(&cache, "mesh").len(), 2);
}

#[test]
fn cache_prune_keeps_what_the_databases_in_use_read_and_removes_the_rest() {
    let dir = scratch("cache-prune");
    let cache = dir.join("cache");
    let _ = std::fs::remove_dir_all(&cache);
    let a = ball_obj(&dir, "a.obj", 33.0);
    let b = ball_obj(&dir, "b.obj", 30.0);
    tables(&a, &cache);
    tables(&b, &cache);
    let of = |stem: &str| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = ["table", "mesh", "stamp"].iter().flat_map(|ext| files_with(&cache, ext)).collect();
        v.retain(|p| p.file_name().unwrap().to_string_lossy().starts_with(&format!("{stem}-")));
        v
    };
    // A table and a stored mesh each, and a stamp where the file had settled before its load.
    let (a_files, b_files) = (of("a"), of("b"));
    assert!([a_files.len(), b_files.len()].iter().all(|n| (2..=3).contains(n)), "{a_files:?} {b_files:?}");
    // A table of format 4, which no load of this build opens.
    let old = cache.join("old-0123456789abcdef.table");
    let mut bytes = postcard::to_stdvec(&Header { magic: "tactus-table".into(), version: 4 }).unwrap();
    bytes.extend_from_slice(&[0; 40]);
    std::fs::write(&old, bytes).unwrap();

    let o = tactus_with_cache(&["cache", "prune", "--dry-run"], &cache);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("would remove") && out.contains("old-0123456789abcdef.table: format 4, which this build does not read"), "{out}");
    assert!(out.contains("would remove 1 file ("), "{out}");
    assert!(old.exists(), "a dry run removes nothing");

    // A kept path that does not exist, or a kept mesh that does not parse: exit 2, the file
    // named, nothing removed.
    let missing = dir.join("missing.obj");
    let o = tactus_with_cache(&["cache", "prune", "--keep", missing.to_str().unwrap()], &cache);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("missing.obj"), "{}", stderr(&o));
    let bad = write(&dir, "bad.obj", "v 0 0\nf 1 2 3\n");
    let o = tactus_with_cache(&["cache", "prune", "--keep", bad.to_str().unwrap()], &cache);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.obj") && stderr(&o).contains("nothing was removed"), "{}", stderr(&o));
    assert!(old.exists() && b_files.iter().all(|p| p.exists()));
    // A kept closed form uses no cache file, but one that does not load stops the prune too
    // (it used to count as a model of no files, and everything else was removed).
    let bad = write(&dir, "twice.toml", "family = \"sphere\"\nradius = 33.0\nradius = 34.0\n");
    let o = tactus_with_cache(&["cache", "prune", "--keep", bad.to_str().unwrap()], &cache);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("twice.toml") && err.contains("duplicate key (line 3, column 1)") && err.contains("nothing was removed"), "{err}");
    assert!(old.exists() && b_files.iter().all(|p| p.exists()));

    // Keeping a: b's files and the old one go, a's stay and still load.
    let o = tactus_with_cache(&["cache", "prune", "--keep", a.to_str().unwrap(), "--json"], &cache);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let removed: Vec<&str> = report["removed"].as_array().unwrap().iter().map(|f| f["path"].as_str().unwrap()).collect();
    assert_eq!(removed.len(), b_files.len() + 1, "{report:#}");
    assert!(b_files.iter().chain([&old]).all(|p| !p.exists() && removed.contains(&p.to_str().unwrap())), "{report:#}");
    assert!(a_files.iter().all(|p| p.exists()));
    assert_eq!(report["kept"], a_files.len());
    let o = tables(&a, &cache);
    assert_eq!(row(&o, "a").1, "cache");
    assert_eq!(mesh_source(&o, "a"), "stored");
}
