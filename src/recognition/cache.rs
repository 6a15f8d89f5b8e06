//! Models cached on disk, two files per mesh file, each stored with a format version, a key and
//! a SHA-256 checksum of its payload; a stale, foreign, old or corrupt file is rebuilt with a
//! warning that says which.
//!
//! - `STEM-HASH.mesh`: the built mesh ([`Mesh::to_stored`]: arrays, no text), keyed by the
//!   SHA-256 of the mesh file's bytes, so that opening a database hashes and copies arrays
//!   instead of parsing text and sorting edges ([`load_mesh`]).
//! - `STEM-HASH.table`: the lookup table and the mesh's nearest-vertex grid (postcard), keyed by
//!   the content hash of the cleaned mesh and the table parameters ([`load_or_build`]).
//!
//! Location: `$TACTUS_CACHE_DIR` if set, else `$HOME/.cache/tactus/tables`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::table::{LookupTable, TableParams};
use crate::geometry::mesh::Mesh;
use crate::geometry::near_grid::{NearGrid, NearGridV5};

/// Bumped whenever the file's layout changes (4: payload checksum; 5: the mesh's nearest-vertex
/// grid stored beside the table; 6: the grid's blocks list their candidates once). A file of
/// format 5 is read and written again as 6: its table and grid are the same.
pub const TABLE_FORMAT_VERSION: u32 = 6;
/// Bumped whenever what a table holds for a mesh changes: it enters the content hash, so a
/// table of another content version is stale (a new file name) and built again. It was the
/// format version up to 5.
pub const TABLE_CONTENT_VERSION: u32 = 5;
const MAGIC: &str = "tactus-table";

/// The head of every cache file, read before anything else (postcard, so files of every version
/// start alike): magic, version, then the SHA-256 of the payload that follows.
#[derive(Serialize, Deserialize)]
struct CacheHeader {
    magic: String,
    version: u32,
}

/// The payload: the content hash it was built for, the table and the mesh's nearest-vertex
/// grid ([`crate::geometry::near_grid`]; absent for tables without a mesh).
#[derive(Serialize, Deserialize)]
struct CachePayload {
    hash: [u8; 32],
    table: LookupTable,
    grid: Option<NearGrid>,
}

/// The payload of format 5: the grid with one list per cell.
#[derive(Serialize, Deserialize)]
struct CachePayloadV5 {
    hash: [u8; 32],
    table: LookupTable,
    grid: Option<NearGridV5>,
}

/// Bumped whenever the stored mesh's layout or what a load derives from a file (the cleaning
/// of [`Mesh::from_triangles`], the adjacency, the normals, the BVH's order) changes.
pub const MESH_FORMAT_VERSION: u32 = 1;
const MESH_MAGIC: &str = "tactus-mesh";

/// The folder holding cached tables.
pub fn cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("TACTUS_CACHE_DIR") {
        return PathBuf::from(d);
    }
    let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(std::env::temp_dir);
    home.join(".cache").join("tactus").join("tables")
}

/// The content hash of a mesh and the table parameters.
pub fn content_hash(mesh: &Mesh, params: &TableParams) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(MAGIC.as_bytes());
    h.update(TABLE_CONTENT_VERSION.to_le_bytes());
    for p in mesh.vertices() {
        for k in 0..3 {
            h.update(p[k].to_le_bytes());
        }
    }
    for t in mesh.triangles() {
        for k in t {
            h.update(k.to_le_bytes());
        }
    }
    h.update(serde_json::to_string(params).unwrap_or_default().as_bytes());
    h.finalize().into()
}

/// Where the cached table of a model file with this hash lives.
pub fn cache_path(model_path: &Path, hash: &[u8; 32]) -> PathBuf {
    let stem = model_path.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
    let hex: String = hash.iter().take(8).map(|b| format!("{b:02x}")).collect();
    cache_dir().join(format!("{stem}-{hex}.table"))
}

/// The key of a mesh file's stored mesh: the SHA-256 of the format version, the extension
/// (which chooses the parser) and the file's bytes.
pub fn mesh_key(model_path: &Path, bytes: &[u8]) -> [u8; 32] {
    let ext = model_path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    let mut h = Sha256::new();
    h.update(MESH_MAGIC.as_bytes());
    h.update(MESH_FORMAT_VERSION.to_le_bytes());
    h.update((ext.len() as u64).to_le_bytes());
    h.update(ext.as_bytes());
    h.update(bytes);
    h.finalize().into()
}

/// Where the stored mesh of a mesh file with this key lives.
pub fn mesh_cache_path(model_path: &Path, key: &[u8; 32]) -> PathBuf {
    cache_path(model_path, key).with_extension("mesh")
}

/// A mesh file's mesh: read from its stored copy in the cache if one matches the file's
/// bytes, else parsed from `bytes` (what [`Mesh::read_file`] read from `model_path`) and
/// stored. Returns the mesh, the warnings of its load (the same either way), whether it came
/// from the cache, and the cache's own warnings (a copy ignored, or not stored). A file that
/// does not parse is an error and stores nothing.
pub fn load_mesh(model_path: &Path, bytes: &[u8]) -> Result<(Mesh, Vec<String>, bool, Vec<String>), crate::geometry::mesh::MeshError> {
    let key = mesh_key(model_path, bytes);
    load_mesh_at(&mesh_cache_path(model_path, &key), &key, || Mesh::from_file_bytes(model_path, bytes))
}

/// [`load_mesh`] with the stored copy's path and key given, and the parse to run on a miss.
pub fn load_mesh_at<E>(
    path: &Path,
    key: &[u8; 32],
    parse: impl FnOnce() -> Result<(Mesh, Vec<String>), E>,
) -> Result<(Mesh, Vec<String>, bool, Vec<String>), E> {
    let mut cache_warnings = Vec::new();
    if path.exists() {
        let read = crate::io::read_capped(path, crate::io::MAX_CACHE_FILE_BYTES, "mesh cache").map_err(|e| e.to_string());
        match read.and_then(|bytes| decode_mesh(&bytes, key)) {
            Ok((mesh, warnings)) => return Ok((mesh, warnings, true, cache_warnings)),
            Err(reason) => cache_warnings.push(format!("{}: cached mesh ignored and rebuilt: {reason}", path.display())),
        }
    }
    let (mesh, warnings) = parse()?;
    if let Err(e) = crate::io::write_atomic(path, &encode_mesh(key, &mesh, &warnings)) {
        cache_warnings.push(format!("{}: could not store the mesh cache: {e}", path.display()));
    }
    Ok((mesh, warnings, false, cache_warnings))
}

/// The bytes of a stored mesh: header, SHA-256 of the payload, payload (the key, then
/// [`Mesh::to_stored`]).
pub fn encode_mesh(key: &[u8; 32], mesh: &Mesh, warnings: &[String]) -> Vec<u8> {
    let mut payload = key.to_vec();
    payload.extend_from_slice(&mesh.to_stored(warnings));
    framed(MESH_MAGIC, MESH_FORMAT_VERSION, &payload)
}

/// Reads a stored mesh's bytes: the mesh and its load's warnings if the header, the checksum,
/// the key and the mesh itself ([`Mesh::from_stored`]) all check, else why not.
pub fn decode_mesh(bytes: &[u8], key: &[u8; 32]) -> Result<(Mesh, Vec<String>), String> {
    let payload = unframed(bytes, MESH_MAGIC, MESH_FORMAT_VERSION, "mesh")?;
    let Some((stored_key, mesh)) = payload.split_at_checked(32) else {
        return Err(format!("truncated: a payload of {} bytes, the key alone is 32", payload.len()));
    };
    if stored_key != key {
        return Err("stale: the mesh file changed".into());
    }
    Mesh::from_stored(mesh).map_err(|e| format!("corrupt mesh: {e}"))
}

/// Header (postcard, the same for every version), SHA-256 of `payload`, `payload`.
fn framed(magic: &str, version: u32, payload: &[u8]) -> Vec<u8> {
    let mut bytes = postcard::to_stdvec(&CacheHeader { magic: magic.into(), version }).unwrap_or_default();
    bytes.extend_from_slice(&Sha256::digest(payload));
    bytes.extend_from_slice(payload);
    bytes
}

/// The payload of [`framed`] bytes if their magic, version and checksum check, else why not.
fn unframed<'a>(bytes: &'a [u8], magic: &str, version: u32, what: &str) -> Result<&'a [u8], String> {
    unframed_of(bytes, magic, &[version], what).map(|(_, payload)| payload)
}

/// [`unframed`] accepting any of `versions` (the first is the one this build writes), with the
/// version read.
fn unframed_of<'a>(bytes: &'a [u8], magic: &str, versions: &[u32], what: &str) -> Result<(u32, &'a [u8]), String> {
    let (header, rest): (CacheHeader, &[u8]) =
        postcard::take_from_bytes(bytes).map_err(|e| format!("corrupt or truncated header ({e})"))?;
    if header.magic != magic {
        return Err(format!("not a tactus {what}"));
    }
    if !versions.contains(&header.version) {
        return Err(format!("format version {} (this build writes {})", header.version, versions.first().copied().unwrap_or(0)));
    }
    let Some((checksum, payload)) = rest.split_at_checked(32) else {
        return Err(format!("truncated: {} bytes after the header, the checksum alone is 32", rest.len()));
    };
    if Sha256::digest(payload).as_slice() != checksum {
        return Err(format!("payload checksum mismatch (SHA-256 of {} payload bytes differs from the stored one): corrupt", payload.len()));
    }
    Ok((header.version, payload))
}

/// Loads the cached table if it is present and valid, otherwise builds it and tries to store it;
/// either way `mesh` ends up with its nearest-vertex grid, read from the same file or built
/// and stored with the table. Returns the table, whether it came from the cache, and any
/// warnings.
pub fn load_or_build(
    model_path: &Path,
    mesh: &Mesh,
    params: &TableParams,
    build: impl FnOnce() -> LookupTable,
) -> (LookupTable, bool, Vec<String>) {
    let hash = content_hash(mesh, params);
    load_or_build_at(&cache_path(model_path, &hash), &hash, Some(mesh), build)
}

/// [`load_or_build`] with the cache file and the content hash given (and the mesh, if any,
/// whose grid is stored beside the table).
pub fn load_or_build_at(
    path: &Path,
    hash: &[u8; 32],
    mesh: Option<&Mesh>,
    build: impl FnOnce() -> LookupTable,
) -> (LookupTable, bool, Vec<String>) {
    let mut warnings = Vec::new();
    if path.exists() {
        let read = crate::io::read_capped(path, crate::io::MAX_CACHE_FILE_BYTES, "table cache").map_err(|e| e.to_string());
        let usable = read.and_then(|bytes| decode_any(&bytes, hash)).and_then(|(table, grid, version)| match (mesh, grid) {
            (None, grid) => Ok((table, grid, version)),
            (Some(mesh), Some(grid)) => mesh.install_near_grid(grid).map(|()| (table, mesh.near_grid().cloned(), version)),
            (Some(_), None) => Err("no nearest-vertex grid stored with the table".to_string()),
        });
        match usable {
            Ok((table, grid, version)) => {
                // A file of an older layout is written again in this one (the same table and
                // grid), so that the next load reads it as it is.
                if version != TABLE_FORMAT_VERSION {
                    match encode(hash, &table, grid.as_ref()) {
                        Ok(bytes) => {
                            if let Err(e) = crate::io::write_atomic(path, &bytes) {
                                warnings.push(format!(
                                    "{}: could not store the table cache in format {TABLE_FORMAT_VERSION}: {e}",
                                    path.display()
                                ));
                            }
                        }
                        Err(e) => warnings.push(format!("could not encode the table cache: {e}")),
                    }
                }
                return (table, true, warnings);
            }
            Err(reason) => warnings.push(format!("{}: cached table ignored and rebuilt: {reason}", path.display())),
        }
    }
    let table = build();
    let grid = mesh.map(Mesh::prepare_near_grid);
    match encode(hash, &table, grid) {
        Ok(bytes) => {
            if let Err(e) = crate::io::write_atomic(path, &bytes) {
                warnings.push(format!("{}: could not store the table cache: {e}", path.display()));
            }
        }
        Err(e) => warnings.push(format!("could not encode the table cache: {e}")),
    }
    (table, false, warnings)
}

/// The bytes of a cache file holding `table` for content hash `hash`: header, SHA-256 of the
/// payload, payload (postcard).
pub fn encode(hash: &[u8; 32], table: &LookupTable, grid: Option<&NearGrid>) -> Result<Vec<u8>, String> {
    encode_version(TABLE_FORMAT_VERSION, hash, table, grid)
}

/// [`encode`] with another format version written in the header (to test old files).
pub fn encode_version(version: u32, hash: &[u8; 32], table: &LookupTable, grid: Option<&NearGrid>) -> Result<Vec<u8>, String> {
    let payload =
        postcard::to_stdvec(&CachePayload { hash: *hash, table: table.clone(), grid: grid.cloned() }).map_err(|e| e.to_string())?;
    Ok(framed(MAGIC, version, &payload))
}

/// The bytes of a cache file of format 5 (the grid with one list per cell), as the builds before
/// format 6 wrote it: for the tests and the fuzzer of the upgrade.
#[doc(hidden)]
pub fn encode_format_5(hash: &[u8; 32], table: &LookupTable, grid: Option<&NearGrid>) -> Result<Vec<u8>, String> {
    let payload = postcard::to_stdvec(&CachePayloadV5 { hash: *hash, table: table.clone(), grid: grid.map(NearGridV5::of) })
        .map_err(|e| e.to_string())?;
    Ok(framed(MAGIC, 5, &payload))
}

/// Reads a cache file's bytes: the table and the grid stored with it if the header, the
/// checksum and the content hash all match, else why not (a sentence for the rebuild warning).
pub fn decode(bytes: &[u8], hash: &[u8; 32]) -> Result<(LookupTable, Option<NearGrid>), String> {
    decode_any(bytes, hash).map(|(table, grid, _)| (table, grid))
}

/// [`decode`], of this build's format or of format 5 (its grid upgraded), with the version read.
fn decode_any(bytes: &[u8], hash: &[u8; 32]) -> Result<(LookupTable, Option<NearGrid>, u32), String> {
    let (version, payload) = unframed_of(bytes, MAGIC, &[TABLE_FORMAT_VERSION, 5], "table")?;
    let corrupt = |e: postcard::Error| format!("corrupt payload ({e})");
    let (file_hash, table, grid) = if version == TABLE_FORMAT_VERSION {
        let file: CachePayload = postcard::from_bytes(payload).map_err(corrupt)?;
        (file.hash, file.table, file.grid)
    } else {
        let file: CachePayloadV5 = postcard::from_bytes(payload).map_err(corrupt)?;
        (file.hash, file.table, file.grid.map(NearGridV5::upgrade).transpose()?)
    };
    if &file_hash != hash {
        return Err("stale: the mesh or the table parameters changed".into());
    }
    Ok((table, grid, version))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::Site;
    use nalgebra::{Point3, Vector3};

    fn table() -> LookupTable {
        let e = |i: u32| super::super::table::TableEntry {
            site: Site::Vertex(i),
            point: Point3::new(i as f64, 0.0, 1.0),
            normal: Vector3::z(),
            k1: 0.1,
            k2: 0.05 * i as f64,
            dir1: Vector3::x(),
        };
        LookupTable::new((0..20).map(e).collect())
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tactus-cache-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("m-0123.table")
    }

    #[test]
    fn a_stored_table_reads_back_from_the_cache() {
        let path = scratch("roundtrip");
        let hash = [7u8; 32];
        let (t, cached, w) = load_or_build_at(&path, &hash, None, table);
        assert!(!cached && w.is_empty(), "{w:?}");
        let (again, cached, w) = load_or_build_at(&path, &hash, None, || panic!("must not rebuild"));
        assert!(cached && w.is_empty(), "{w:?}");
        assert_eq!(again, t);
    }

    #[test]
    fn a_flipped_payload_byte_is_rebuilt_with_a_checksum_warning() {
        let path = scratch("flip");
        let hash = [7u8; 32];
        let mut bytes = encode(&hash, &table(), None).unwrap();
        let last = bytes.len() - 10;
        bytes[last] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let mut rebuilt = false;
        let (t, cached, w) = load_or_build_at(&path, &hash, None, || {
            rebuilt = true;
            table()
        });
        assert!(rebuilt && !cached);
        assert_eq!(t, table());
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("checksum mismatch") && w[0].contains("rebuilt"), "{w:?}");
        // The rebuilt file replaced the corrupt one.
        assert!(decode(&std::fs::read(&path).unwrap(), &hash).is_ok());
    }

    #[test]
    fn a_table_built_for_other_content_is_rebuilt_as_stale() {
        let path = scratch("stale");
        std::fs::write(&path, encode(&[1u8; 32], &table(), None).unwrap()).unwrap();
        let (_, cached, w) = load_or_build_at(&path, &[2u8; 32], None, table);
        assert!(!cached);
        assert!(w.len() == 1 && w[0].contains("stale: the mesh or the table parameters changed"), "{w:?}");
    }

    #[test]
    fn an_older_format_version_is_rebuilt_with_a_version_warning() {
        let path = scratch("version");
        let hash = [3u8; 32];
        std::fs::write(&path, encode_version(4, &hash, &table(), None).unwrap()).unwrap();
        let (_, cached, w) = load_or_build_at(&path, &hash, None, table);
        assert!(!cached);
        let expected = format!("format version 4 (this build writes {TABLE_FORMAT_VERSION})");
        assert!(w.len() == 1 && w[0].contains(&expected), "{w:?}");
    }

    /// A table file of format 5 (each grid cell its own list) is read as it is, its grid
    /// shared per block, and written again in this build's format: the same table, the same
    /// grid, no warning, and no rebuild (the content hash, and so the file name, is the same).
    #[test]
    fn a_format_5_file_is_read_and_written_again_in_this_format() {
        let path = scratch("format-5");
        let mesh = crate::geometry::mesh::test_shapes::icosphere(30.0, 12);
        let params = TableParams::default();
        let hash = content_hash(&mesh, &params);
        let grid = mesh.prepare_near_grid().clone();
        assert!(grid.is_shared());
        let old = encode_format_5(&hash, &table(), Some(&grid)).unwrap();
        std::fs::write(&path, &old).unwrap();
        let fresh = crate::geometry::mesh::test_shapes::icosphere(30.0, 12);
        let (t, cached, w) = load_or_build_at(&path, &hash, Some(&fresh), || panic!("rebuilt"));
        assert!(cached && w.is_empty(), "{w:?}");
        assert_eq!(t.entries.len(), table().entries.len());
        assert_eq!(fresh.near_grid(), Some(&grid));
        let bytes = std::fs::read(&path).unwrap();
        let (version, _) = unframed_of(&bytes, MAGIC, &[TABLE_FORMAT_VERSION], "table").unwrap();
        assert_eq!(version, TABLE_FORMAT_VERSION);
        assert_eq!(decode(&bytes, &hash).unwrap().1, Some(grid.clone()));
        assert!(bytes.len() < old.len(), "the shared grid is smaller on disk too");
        // A format-5 grid whose layout does not check is refused with the reason, and rebuilt.
        let mut broken = NearGridV5::of(&grid);
        broken.corrupt_cell_start_for_tests();
        let old = postcard::to_stdvec(&CachePayloadV5 { hash, table: table(), grid: Some(broken) }).unwrap();
        std::fs::write(&path, framed(MAGIC, 5, &old)).unwrap();
        let fresh = crate::geometry::mesh::test_shapes::icosphere(30.0, 12);
        let (_, cached, w) = load_or_build_at(&path, &hash, Some(&fresh), table);
        assert!(!cached && w.len() == 1 && w[0].contains("nearest-vertex grid: cell ranges out of order"), "{w:?}");
    }

    /// An OBJ file of an icosphere with one degenerate face (a load warning), in `dir`.
    fn obj_file(dir: &Path) -> (PathBuf, Vec<u8>) {
        let mesh = crate::geometry::mesh::test_shapes::icosphere(10.0, 3);
        let path = dir.join("ball.obj");
        mesh.write_obj(&path).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(b"f 1 1 2\n");
        std::fs::write(&path, &bytes).unwrap();
        (path, bytes)
    }

    #[test]
    fn a_stored_mesh_reads_back_with_its_load_warnings_and_a_changed_file_is_parsed_again() {
        let dir = scratch("mesh").parent().unwrap().to_path_buf();
        let (obj, bytes) = obj_file(&dir);
        let key = mesh_key(&obj, &bytes);
        let path = dir.join("ball.mesh");
        let parse = || Mesh::from_file_bytes(&obj, &bytes);
        let (built, warnings, cached, w) = load_mesh_at(&path, &key, parse).unwrap();
        assert!(!cached && w.is_empty(), "{w:?}");
        assert!(warnings.len() == 1 && warnings[0].contains("dropped 1 degenerate faces"), "{warnings:?}");
        let (again, warnings_again, cached, w) = load_mesh_at(&path, &key, || -> Result<_, String> { panic!("must not parse") }).unwrap();
        assert!(cached && w.is_empty(), "{w:?}");
        assert_eq!(warnings_again, warnings);
        assert_eq!(again.vertices(), built.vertices());
        assert_eq!(again.triangles(), built.triangles());
        assert_eq!(content_hash(&again, &TableParams::default()), content_hash(&built, &TableParams::default()));

        // Another file's bytes give another key; the copy under the old key is stale.
        let mut edited = bytes.clone();
        edited.extend_from_slice(b"# edited\n");
        let other = mesh_key(&obj, &edited);
        assert_ne!(other, key);
        std::fs::copy(&path, dir.join("stale.mesh")).unwrap();
        let (_, _, cached, w) = load_mesh_at(&dir.join("stale.mesh"), &other, parse).unwrap();
        assert!(!cached && w.len() == 1 && w[0].contains("stale: the mesh file changed"), "{w:?}");
        // The same bytes under another extension are another parse.
        assert_ne!(mesh_key(&obj.with_extension("ply"), &bytes), key);
    }

    #[test]
    fn a_corrupt_or_truncated_stored_mesh_is_parsed_again_with_the_reason_and_replaced() {
        let dir = scratch("mesh-corrupt").parent().unwrap().to_path_buf();
        let (obj, bytes) = obj_file(&dir);
        let key = mesh_key(&obj, &bytes);
        let (mesh, warnings) = Mesh::from_file_bytes(&obj, &bytes).unwrap();
        let good = encode_mesh(&key, &mesh, &warnings);
        let path = dir.join("ball.mesh");
        let mut flipped = good.clone();
        let at = flipped.len() / 2;
        flipped[at] ^= 1;
        for (bad, reason) in
            [(flipped, "checksum mismatch"), (good[..good.len() - 3].to_vec(), "checksum mismatch"), (good[..20].to_vec(), "truncated")]
        {
            std::fs::write(&path, &bad).unwrap();
            let (_, _, cached, w) = load_mesh_at(&path, &key, || Mesh::from_file_bytes(&obj, &bytes)).unwrap();
            assert!(!cached && w.len() == 1 && w[0].contains(reason) && w[0].contains("ball.mesh"), "{w:?}");
            assert!(decode_mesh(&std::fs::read(&path).unwrap(), &key).is_ok(), "the parsed mesh replaced the bad copy");
        }
        for n in 0..good.len().min(400) {
            assert!(decode_mesh(&good[..n], &key).is_err(), "prefix of {n} bytes accepted");
        }
        let table = encode(&key, &table(), None).unwrap();
        assert_eq!(decode_mesh(&table, &key).unwrap_err(), "not a tactus mesh");
    }

    #[test]
    fn a_mesh_file_that_does_not_parse_is_an_error_and_stores_nothing() {
        let dir = scratch("mesh-bad").parent().unwrap().to_path_buf();
        let obj = dir.join("bad.obj");
        let bytes = b"v 0 0 0\nv 1 0 0\nf 1 2 3\n".to_vec();
        std::fs::write(&obj, &bytes).unwrap();
        let path = dir.join("bad.mesh");
        assert!(load_mesh_at(&path, &mesh_key(&obj, &bytes), || Mesh::from_file_bytes(&obj, &bytes)).is_err());
        assert!(!path.exists());
    }

    #[test]
    fn every_truncation_of_a_cache_file_is_refused() {
        let hash = [9u8; 32];
        let bytes = encode(&hash, &table(), None).unwrap();
        for n in 0..bytes.len() {
            assert!(decode(&bytes[..n], &hash).is_err(), "prefix of {n} bytes accepted");
        }
        assert_eq!(decode(&bytes, &hash).unwrap().0, table());
    }
}
