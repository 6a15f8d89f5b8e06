//! Lookup tables cached on disk: built once per mesh and parameter set, stored with a format
//! version and a content hash; a stale, foreign or corrupt cache is rebuilt with a warning.
//!
//! Location: `$TACTUS_CACHE_DIR` if set, else `$HOME/.cache/tactus/tables`, one file per model
//! named `STEM-HASH.table` (postcard).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::model::TableParams;
use super::table::LookupTable;
use crate::geometry::mesh::Mesh;

/// Bumped whenever the table's meaning or layout changes.
pub const TABLE_FORMAT_VERSION: u32 = 3;
const MAGIC: &str = "tactus-table";

#[derive(Serialize, Deserialize)]
struct CacheFile {
    magic: String,
    version: u32,
    hash: [u8; 32],
    table: LookupTable,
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

/// Loads the cached table if it is present and valid, otherwise builds it and tries to store it.
/// Returns the table, whether it came from the cache, and any warnings.
pub fn load_or_build(
    model_path: &Path,
    mesh: &Mesh,
    params: &TableParams,
    build: impl FnOnce() -> LookupTable,
) -> (LookupTable, bool, Vec<String>) {
    let hash = content_hash(mesh, params);
    let path = cache_path(model_path, &hash);
    let mut warnings = Vec::new();
    if path.exists() {
        match std::fs::read(&path).map_err(|e| e.to_string()).and_then(|bytes| decode(&bytes, &hash)) {
            Ok(table) => return (table, true, warnings),
            Err(reason) => warnings.push(format!("{}: cached table ignored and rebuilt: {reason}", path.display())),
        }
    }
    let table = build();
    let file = CacheFile { magic: MAGIC.into(), version: TABLE_FORMAT_VERSION, hash, table };
    match postcard::to_stdvec(&file) {
        Ok(bytes) => {
            if let Err(e) = crate::io::write_atomic(&path, &bytes) {
                warnings.push(format!("{}: could not store the table cache: {e}", path.display()));
            }
        }
        Err(e) => warnings.push(format!("could not encode the table cache: {e}")),
    }
    (file.table, false, warnings)
}

fn decode(bytes: &[u8], hash: &[u8; 32]) -> Result<LookupTable, String> {
    let file: CacheFile = postcard::from_bytes(bytes).map_err(|e| format!("corrupt or truncated ({e})"))?;
    if file.magic != MAGIC {
        return Err("not a tactus table".into());
    }
    if file.version != TABLE_FORMAT_VERSION {
        return Err(format!("format version {} (this build writes {TABLE_FORMAT_VERSION})", file.version));
    }
    if &file.hash != hash {
        return Err("stale: the mesh or the table parameters changed".into());
    }
    Ok(file.table)
}
