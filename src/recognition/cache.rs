//! Lookup tables cached on disk: built once per mesh and parameter set, stored with a format
//! version, a content hash and a SHA-256 checksum of the payload; a stale, foreign, old or corrupt
//! cache is rebuilt with a warning that says which.
//!
//! Location: `$TACTUS_CACHE_DIR` if set, else `$HOME/.cache/tactus/tables`, one file per model
//! named `STEM-HASH.table` (postcard).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::table::{LookupTable, TableParams};
use crate::geometry::mesh::Mesh;
use crate::geometry::near_grid::NearGrid;

/// Bumped whenever the table's meaning or the file's layout changes (4: payload checksum; 5:
/// the mesh's nearest-vertex grid stored beside the table).
pub const TABLE_FORMAT_VERSION: u32 = 5;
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
    h.update(TABLE_FORMAT_VERSION.to_le_bytes());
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
        let usable = read.and_then(|bytes| decode(&bytes, hash)).and_then(|(table, grid)| match (mesh, grid) {
            (None, _) => Ok(table),
            (Some(mesh), Some(grid)) => mesh.install_near_grid(grid).map(|()| table),
            (Some(_), None) => Err("no nearest-vertex grid stored with the table".to_string()),
        });
        match usable {
            Ok(table) => return (table, true, warnings),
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
    let mut bytes = postcard::to_stdvec(&CacheHeader { magic: MAGIC.into(), version }).map_err(|e| e.to_string())?;
    bytes.extend_from_slice(&Sha256::digest(&payload));
    bytes.extend_from_slice(&payload);
    Ok(bytes)
}

/// Reads a cache file's bytes: the table and the grid stored with it if the header, the
/// checksum and the content hash all match, else why not (a sentence for the rebuild warning).
pub fn decode(bytes: &[u8], hash: &[u8; 32]) -> Result<(LookupTable, Option<NearGrid>), String> {
    let (header, rest): (CacheHeader, &[u8]) =
        postcard::take_from_bytes(bytes).map_err(|e| format!("corrupt or truncated header ({e})"))?;
    if header.magic != MAGIC {
        return Err("not a tactus table".into());
    }
    if header.version != TABLE_FORMAT_VERSION {
        return Err(format!("format version {} (this build writes {TABLE_FORMAT_VERSION})", header.version));
    }
    let Some((checksum, payload)) = rest.split_at_checked(32) else {
        return Err(format!("truncated: {} bytes after the header, the checksum alone is 32", rest.len()));
    };
    if Sha256::digest(payload).as_slice() != checksum {
        return Err(format!("payload checksum mismatch (SHA-256 of {} payload bytes differs from the stored one): corrupt", payload.len()));
    }
    let file: CachePayload = postcard::from_bytes(payload).map_err(|e| format!("corrupt payload ({e})"))?;
    if &file.hash != hash {
        return Err("stale: the mesh or the table parameters changed".into());
    }
    Ok((file.table, file.grid))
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
        std::fs::write(&path, encode_version(TABLE_FORMAT_VERSION - 1, &hash, &table(), None).unwrap()).unwrap();
        let (_, cached, w) = load_or_build_at(&path, &hash, None, table);
        assert!(!cached);
        let expected = format!("format version {} (this build writes {TABLE_FORMAT_VERSION})", TABLE_FORMAT_VERSION - 1);
        assert!(w.len() == 1 && w[0].contains(&expected), "{w:?}");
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
