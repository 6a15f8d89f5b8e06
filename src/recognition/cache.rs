//! Models cached on disk, three files per mesh file, each stored with a format version and a
//! checksum of its payload; a stale, foreign, old or corrupt file is rebuilt with a warning
//! that says which.
//!
//! - `STEM-HASH.mesh`: the built mesh ([`Mesh::to_stored`]: arrays, no text), keyed by the
//!   SHA-256 of the mesh file's bytes, so that opening a database copies arrays instead of
//!   parsing text and sorting edges ([`load_mesh_file`]).
//! - `STEM-HASH.table`: the lookup table and the mesh's nearest-vertex grid (postcard), keyed by
//!   the content hash of the cleaned mesh and the table parameters ([`load_or_build`]).
//! - `STEM-PATH.stamp`: the key of the mesh file at a path, with the file's size, times, inode
//!   and device when it was hashed ([`file_key`]): while those are unchanged, a load takes the
//!   key from the stamp and reads neither the mesh file nor its hash. After it, the content
//!   hashes its mesh's tables were found under ([`TableKeys`]), so that a load does not hash
//!   the mesh either.
//!
//! The keys are SHA-256: two different files must never share a cached model. The payload
//! checksums only catch a damaged file (a bit flipped, a write cut short), so they are xxh3-128
//! (formats from table 7 and mesh 2 on), which costs a few per cent of SHA-256; a crafted file
//! that passes its checksum is refused by the checks of its content. Files of the older formats
//! (SHA-256 checksums) are read and written again in the new one.
//!
//! Location: `$TACTUS_CACHE_DIR` if set, else `$HOME/.cache/tactus/tables`. What it holds that
//! no load reads again is removed by [`prune`] (`tactus cache prune`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::table::{LookupTable, TableParams};
use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_io::MeshFormat;
use crate::geometry::near_grid::{NearGrid, NearGridV5, NearGridV6};

pub mod prune;

/// Bumped whenever the file's layout changes (4: payload checksum; 5: the mesh's nearest-vertex
/// grid stored beside the table; 6: the grid's blocks list their candidates once; 7: an
/// xxh3-128 checksum instead of SHA-256, and the entries and the grid's arrays as byte strings
/// instead of a varint per number). A file of format 5 or 6 is read and written again as 7: its
/// table and grid are the same.
pub const TABLE_FORMAT_VERSION: u32 = 7;
/// Bumped whenever what a table holds for a mesh changes: it enters the content hash, so a
/// table of another content version is stale (a new file name) and built again. It was the
/// format version up to 5.
pub const TABLE_CONTENT_VERSION: u32 = 5;
/// The table formats this build reads, the one it writes first.
const TABLE_FORMATS_READ: [u32; 3] = [TABLE_FORMAT_VERSION, 6, 5];
const MAGIC: &str = "tactus-table";

/// The head of every cache file, read before anything else (postcard, so files of every version
/// start alike): magic, version, then the checksum of the payload that follows ([`Checksum`]).
#[derive(Serialize, Deserialize)]
struct CacheHeader {
    magic: String,
    version: u32,
}

/// The payload: the content hash it was built for, the table's entries and the mesh's
/// nearest-vertex grid ([`crate::geometry::near_grid`]; absent for tables without a mesh). The
/// entries and the grid's arrays are byte strings of fixed-width little-endian numbers
/// ([`raw_entries`], [`crate::io::le_array`]), read back at the speed of a copy.
#[derive(Serialize, Deserialize)]
struct CachePayload<'a> {
    hash: [u8; 32],
    /// [`raw_entries`].
    #[serde(borrow)]
    entries: &'a [u8],
    grid: Option<NearGrid>,
}

/// [`CachePayload`] borrowed, to write.
#[derive(Serialize)]
struct CachePayloadRef<'a> {
    hash: &'a [u8; 32],
    entries: &'a [u8],
    grid: Option<&'a NearGrid>,
}

/// The payload of format 6: the table and the grid with a postcard varint per number.
#[derive(Serialize, Deserialize)]
struct CachePayloadV6 {
    hash: [u8; 32],
    table: LookupTable,
    grid: Option<NearGridV6>,
}

/// A table's entries as one byte string of [`raw_entries::SIZE`]-byte records: the site (a tag
/// byte, 0 for `(u, v)` and 1 for a vertex, then 16 bytes: two f64, or the vertex's u32 and 12
/// zero bytes), then the point, the normal, `k1`, `k2` and `dir1` (11 f64), all little-endian.
mod raw_entries {
    use nalgebra::{Point3, Vector3};

    use crate::recognition::table::TableEntry;
    use crate::trace::Site;

    /// Bytes per entry.
    pub const SIZE: usize = 1 + 16 + 11 * 8;

    /// The records of `entries`.
    pub fn to_bytes(entries: &[TableEntry]) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(entries.len() * SIZE);
        for e in entries {
            match e.site {
                Site::Uv { u, v } => {
                    bytes.push(0);
                    bytes.extend_from_slice(&u.to_le_bytes());
                    bytes.extend_from_slice(&v.to_le_bytes());
                }
                Site::Vertex(i) => {
                    bytes.push(1);
                    bytes.extend_from_slice(&i.to_le_bytes());
                    bytes.extend_from_slice(&[0; 12]);
                }
            }
            let numbers = [e.point.x, e.point.y, e.point.z, e.normal.x, e.normal.y, e.normal.z, e.k1, e.k2, e.dir1.x, e.dir1.y, e.dir1.z];
            for x in numbers {
                bytes.extend_from_slice(&x.to_le_bytes());
            }
        }
        bytes
    }

    /// The entries of records, or which one is wrong and how.
    pub fn of_bytes(bytes: &[u8]) -> Result<Vec<TableEntry>, String> {
        if !bytes.len().is_multiple_of(SIZE) {
            return Err(format!("table entries of {} bytes, not a whole number of {SIZE}-byte entries", bytes.len()));
        }
        bytes.chunks_exact(SIZE).enumerate().map(|(i, r)| entry(r).map_err(|e| format!("table entry {i}: {e}"))).collect()
    }

    fn entry(r: &[u8]) -> Result<TableEntry, String> {
        let f = |k: usize| f64::from_le_bytes(r[17 + 8 * k..25 + 8 * k].try_into().unwrap_or([0; 8]));
        let site = match r[0] {
            0 => Site::Uv {
                u: f64::from_le_bytes(r[1..9].try_into().unwrap_or([0; 8])),
                v: f64::from_le_bytes(r[9..17].try_into().unwrap_or([0; 8])),
            },
            1 if r[5..17].iter().all(|&b| b == 0) => Site::Vertex(u32::from_le_bytes(r[1..5].try_into().unwrap_or([0; 4]))),
            1 => return Err("a vertex site with nonzero padding".into()),
            t => return Err(format!("site tag {t}, not 0 (u, v) or 1 (a vertex)")),
        };
        Ok(TableEntry {
            site,
            point: Point3::new(f(0), f(1), f(2)),
            normal: Vector3::new(f(3), f(4), f(5)),
            k1: f(6),
            k2: f(7),
            dir1: Vector3::new(f(8), f(9), f(10)),
        })
    }
}

/// The payload of format 5: the grid with one list per cell.
#[derive(Serialize, Deserialize)]
struct CachePayloadV5 {
    hash: [u8; 32],
    table: LookupTable,
    grid: Option<NearGridV5>,
}

/// Bumped whenever the stored mesh's file layout changes (2: an xxh3-128 checksum instead of
/// SHA-256; 3: the positions as f32 offsets from an origin and the normals as f32). Formats 1
/// and 2 held the positions before their rounding to f32 (content version 1), so no file of
/// theirs is of this build's content: they are not read.
pub const MESH_FORMAT_VERSION: u32 = 3;
/// Bumped whenever what a load derives from a file (the cleaning of [`Mesh::from_triangles`],
/// the adjacency, the normals, the BVH's order) changes: it enters the key ([`mesh_key`]), so a
/// stored mesh of another content version is stale. It was the format version up to 1; 2: the
/// positions rounded to f32 offsets from an origin ([`crate::geometry::positions`]).
pub const MESH_CONTENT_VERSION: u32 = 2;
/// The stored-mesh formats this build reads, the one it writes first.
const MESH_FORMATS_READ: [u32; 1] = [MESH_FORMAT_VERSION];
const MESH_MAGIC: &str = "tactus-mesh";
const STAMP_MAGIC: &str = "tactus-stamp";
const STAMP_FORMAT_VERSION: u32 = 1;

/// How a cache file's payload is checked, by its format version.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Checksum {
    /// SHA-256, 32 bytes (tables up to format 6, meshes of format 1).
    Sha256,
    /// xxh3-128, 16 bytes, little-endian.
    Xxh3,
}

impl Checksum {
    fn len(self) -> usize {
        match self {
            Checksum::Sha256 => 32,
            Checksum::Xxh3 => 16,
        }
    }

    fn of(self, payload: &[u8]) -> Vec<u8> {
        match self {
            Checksum::Sha256 => Sha256::digest(payload).to_vec(),
            Checksum::Xxh3 => xxhash_rust::xxh3::xxh3_128(payload).to_le_bytes().to_vec(),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Checksum::Sha256 => "SHA-256",
            Checksum::Xxh3 => "xxh3-128",
        }
    }

    /// The checksum of a file of `magic` in format `version`.
    fn of_format(magic: &str, version: u32) -> Checksum {
        match (magic, version) {
            (MAGIC, ..=6) | (MESH_MAGIC, ..=1) => Checksum::Sha256,
            _ => Checksum::Xxh3,
        }
    }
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
    h.update(TABLE_CONTENT_VERSION.to_le_bytes());
    // The coordinates and then the indices, little-endian, fed a buffer at a time: the same
    // bytes as one update per number, without the cost of a call per number.
    let mut buffer = Vec::with_capacity(1 << 16);
    let feed = |bytes: &[u8], buffer: &mut Vec<u8>, h: &mut Sha256| {
        buffer.extend_from_slice(bytes);
        if buffer.len() >= (1 << 16) - 24 {
            h.update(&buffer[..]);
            buffer.clear();
        }
    };
    for p in mesh.vertices().iter() {
        for k in 0..3 {
            feed(&p[k].to_le_bytes(), &mut buffer, &mut h);
        }
    }
    for t in mesh.triangles().iter() {
        for k in t {
            feed(&k.to_le_bytes(), &mut buffer, &mut h);
        }
    }
    h.update(&buffer);
    h.update(serde_json::to_string(params).unwrap_or_default().as_bytes());
    h.finalize().into()
}

/// Where the cached table of a model file with this hash lives.
pub fn cache_path(model_path: &Path, hash: &[u8; 32]) -> PathBuf {
    let stem = model_path.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
    let hex: String = hash.iter().take(8).map(|b| format!("{b:02x}")).collect();
    cache_dir().join(format!("{stem}-{hex}.table"))
}

/// The extension of a mesh file as its key takes it (it chooses the parser): lower case.
fn key_extension(model_path: &Path) -> String {
    model_path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default()
}

/// The key of a mesh file's stored mesh: the SHA-256 of the content version, the extension
/// (which chooses the parser) and the file's bytes.
pub fn mesh_key(model_path: &Path, bytes: &[u8]) -> [u8; 32] {
    let ext = key_extension(model_path);
    let mut h = Sha256::new();
    h.update(MESH_MAGIC.as_bytes());
    h.update(MESH_CONTENT_VERSION.to_le_bytes());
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
    load_mesh_hashed(model_path, &mesh_key(model_path, bytes), bytes)
}

/// A mesh file's mesh as [`load_mesh_file`] loaded it.
#[derive(Debug)]
pub struct LoadedMesh {
    /// The mesh.
    pub mesh: Mesh,
    /// The warnings of its load (the same whether parsed or read from the cache).
    pub warnings: Vec<String>,
    /// Whether it was read from its stored copy.
    pub from_cache: bool,
    /// The cache's own warnings (a copy ignored, or not stored).
    pub cache_warnings: Vec<String>,
    /// Where the content hashes of its tables are remembered ([`TableKeys`]), when its file is
    /// stamped and the mesh is that of the stamp's key.
    pub memo: Option<KeyMemo>,
}

/// [`load_mesh`] of the mesh file at `model_path`, reading it only when its stamp
/// ([`file_key`]) does not give its key or the stored copy under that key does not load.
pub fn load_mesh_file(model_path: &Path) -> Result<LoadedMesh, crate::geometry::mesh::MeshError> {
    let loaded = |(mesh, warnings, from_cache, cache_warnings), memo| LoadedMesh { mesh, warnings, from_cache, cache_warnings, memo };
    let (key, memo) = match file_key_memo_in(&cache_dir(), model_path, stamps_trusted(), STAMP_SETTLE_SECONDS) {
        (FileKey::Stamped(key), memo) => (key, memo),
        // The stamp just written, if any, is of these bytes' key, and so of the mesh they give.
        (FileKey::Read { key, bytes }, memo) => return Ok(loaded(load_mesh_hashed(model_path, &key, &bytes)?, memo)),
        (FileKey::Unstamped, _) => {
            let bytes = Mesh::read_file(model_path)?;
            return Ok(loaded(load_mesh(model_path, &bytes)?, None));
        }
    };
    let stored = mesh_cache_path(model_path, &key);
    if let Ok(bytes) = crate::io::read_capped(&stored, crate::io::MAX_CACHE_FILE_BYTES, "mesh cache")
        && let Ok((mesh, warnings, version)) = decode_mesh_any(&bytes, &key)
        && version == MESH_FORMAT_VERSION
    {
        return Ok(loaded((mesh, warnings, true, Vec::new()), memo));
    }
    // No usable copy under the stamped key (removed, damaged, of an older format): the bytes
    // decide, as without a stamp, and the warnings say why. Their key may no longer be the
    // stamp's, so nothing is remembered for it.
    let bytes = Mesh::read_file(model_path)?;
    Ok(loaded(load_mesh(model_path, &bytes)?, None))
}

/// [`load_mesh`] with the key of `bytes` already computed.
fn load_mesh_hashed(
    model_path: &Path,
    key: &[u8; 32],
    bytes: &[u8],
) -> Result<(Mesh, Vec<String>, bool, Vec<String>), crate::geometry::mesh::MeshError> {
    load_mesh_at(&mesh_cache_path(model_path, key), key, || Mesh::from_file_bytes(model_path, bytes))
}

/// [`load_mesh`] with the stored copy's path and key given, and the parse to run on a miss. A
/// copy of an older format is read and written again in this one.
pub fn load_mesh_at<E>(
    path: &Path,
    key: &[u8; 32],
    parse: impl FnOnce() -> Result<(Mesh, Vec<String>), E>,
) -> Result<(Mesh, Vec<String>, bool, Vec<String>), E> {
    let mut cache_warnings = Vec::new();
    if path.exists() {
        let read = crate::io::read_capped(path, crate::io::MAX_CACHE_FILE_BYTES, "mesh cache").map_err(|e| e.to_string());
        match read.and_then(|bytes| decode_mesh_any(&bytes, key)) {
            Ok((mesh, warnings, version)) => {
                if version != MESH_FORMAT_VERSION
                    && let Err(e) = crate::io::write_atomic(path, &encode_mesh(key, &mesh, &warnings))
                {
                    cache_warnings.push(format!("{}: could not store the mesh cache in format {MESH_FORMAT_VERSION}: {e}", path.display()));
                }
                return Ok((mesh, warnings, true, cache_warnings));
            }
            Err(reason) => cache_warnings.push(format!("{}: cached mesh ignored and rebuilt: {reason}", path.display())),
        }
    }
    let (mesh, warnings) = parse()?;
    if let Err(e) = crate::io::write_atomic(path, &encode_mesh(key, &mesh, &warnings)) {
        cache_warnings.push(format!("{}: could not store the mesh cache: {e}", path.display()));
    }
    Ok((mesh, warnings, false, cache_warnings))
}

/// The bytes of a stored mesh: header, checksum of the payload, payload (the key, then
/// [`Mesh::to_stored`]).
pub fn encode_mesh(key: &[u8; 32], mesh: &Mesh, warnings: &[String]) -> Vec<u8> {
    encode_mesh_version(MESH_FORMAT_VERSION, key, mesh, warnings)
}

/// [`encode_mesh`] in format `version` (1: with a SHA-256 checksum, as the builds before
/// format 2 wrote it, around today's payload; for the tests and the fuzzer of the refusal).
#[doc(hidden)]
pub fn encode_mesh_version(version: u32, key: &[u8; 32], mesh: &Mesh, warnings: &[String]) -> Vec<u8> {
    let mut payload = key.to_vec();
    payload.extend_from_slice(&mesh.to_stored(warnings));
    framed(MESH_MAGIC, version, &payload)
}

/// Reads a stored mesh's bytes: the mesh and its load's warnings if the header, the checksum,
/// the key and the mesh itself ([`Mesh::from_stored`]) all check, else why not.
pub fn decode_mesh(bytes: &[u8], key: &[u8; 32]) -> Result<(Mesh, Vec<String>), String> {
    decode_mesh_any(bytes, key).map(|(mesh, warnings, _)| (mesh, warnings))
}

/// [`decode_mesh`] of a format this build reads ([`MESH_FORMATS_READ`]), with the version read.
fn decode_mesh_any(bytes: &[u8], key: &[u8; 32]) -> Result<(Mesh, Vec<String>, u32), String> {
    let (version, payload) = unframed_of(bytes, MESH_MAGIC, &MESH_FORMATS_READ, "mesh")?;
    let Some((stored_key, mesh)) = payload.split_at_checked(32) else {
        return Err(format!("truncated: a payload of {} bytes, the key alone is 32", payload.len()));
    };
    if stored_key != key {
        return Err("stale: the mesh file changed".into());
    }
    let (mesh, warnings) = Mesh::from_stored(mesh).map_err(|e| format!("corrupt mesh: {e}"))?;
    Ok((mesh, warnings, version))
}

/// Header (postcard, the same for every version), checksum of `payload` (by the version),
/// `payload`.
fn framed(magic: &str, version: u32, payload: &[u8]) -> Vec<u8> {
    let mut bytes = postcard::to_stdvec(&CacheHeader { magic: magic.into(), version }).unwrap_or_default();
    bytes.extend_from_slice(&Checksum::of_format(magic, version).of(payload));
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
    let checksum = Checksum::of_format(magic, header.version);
    let Some((stored, payload)) = rest.split_at_checked(checksum.len()) else {
        return Err(format!("truncated: {} bytes after the header, the checksum alone is {}", rest.len(), checksum.len()));
    };
    if checksum.of(payload) != stored {
        return Err(format!(
            "payload checksum mismatch ({} of {} payload bytes differs from the stored one): corrupt",
            checksum.name(),
            payload.len()
        ));
    }
    Ok((header.version, payload))
}

/// Rewrites the checksum of framed bytes to that of their payload, whatever the payload holds
/// and whichever checksum the version in their header names: the fuzzer's way past the door.
#[doc(hidden)]
pub fn reseal(bytes: &mut [u8]) {
    let Ok((header, rest)) = postcard::take_from_bytes::<CacheHeader>(bytes) else {
        return;
    };
    let at = bytes.len() - rest.len();
    let checksum = Checksum::of_format(&header.magic, header.version);
    if let Some(payload) = bytes.get(at + checksum.len()..) {
        let sum = checksum.of(payload);
        bytes[at..at + checksum.len()].copy_from_slice(&sum);
    }
}

/// What [`file_key`] found.
#[derive(Debug)]
pub enum FileKey {
    /// The file's stamp matches it: its key, the file not read.
    Stamped([u8; 32]),
    /// The file was read and hashed (no stamp, or one that no longer matches); a stamp was
    /// written when the file looked settled.
    Read {
        /// Its key ([`mesh_key`]).
        key: [u8; 32],
        /// Its bytes, for the parse.
        bytes: Vec<u8>,
    },
    /// No stamp can be kept for it (not a Unix file system, a path that does not resolve, an
    /// extension that names no mesh format, or a file that cannot be read or is too large):
    /// the caller reads it, and names the error if there is one.
    Unstamped,
}

/// What a stamp records of a mesh file: the canonical path's bytes, the size, the modification
/// and status-change times (seconds and nanoseconds), the inode and the device.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct FileIdentity {
    path: Vec<u8>,
    len: u64,
    modified: (i64, i64),
    changed: (i64, i64),
    inode: u64,
    device: u64,
}

/// A stamp file's payload: the file, and the key with everything else it was computed from
/// (the content version and the extension), so that a build of another content version, or
/// another name of the same file, does not take it.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Stamp {
    file: FileIdentity,
    content_version: u32,
    extension: String,
    key: [u8; 32],
}

/// The content hashes ([`content_hash`]) that the tables of a stamped file's mesh were found
/// under, by table parameters ([`params_digest`]), so that a load of the file does not hash its
/// mesh again: written after a stamp's own payload, where builds that do not read them ignore
/// them (postcard stops at the end of a value). They belong to the stamp's key: the content
/// hash is a function of the mesh, which is one of the key (the file's bytes and the content
/// version), and of the parameters, so they are as sure as the key itself.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TableKeys(Vec<([u8; 32], [u8; 32])>);

/// The most table keys a stamp keeps (the latest): one per set of table parameters in use.
const TABLE_KEYS_KEPT: usize = 8;

impl TableKeys {
    /// The content hash remembered for `params`.
    fn get(&self, params: &TableParams) -> Option<[u8; 32]> {
        let digest = params_digest(params);
        self.0.iter().find(|(p, _)| *p == digest).map(|(_, h)| *h)
    }

    /// Remembers `hash` for `params` (the latest first).
    fn insert(&mut self, params: &TableParams, hash: [u8; 32]) {
        let digest = params_digest(params);
        self.0.retain(|(p, _)| *p != digest);
        self.0.insert(0, (digest, hash));
        self.0.truncate(TABLE_KEYS_KEPT);
    }
}

/// What enters a table's content hash besides the mesh: the table format's magic, its content
/// version and the parameters, as [`content_hash`] feeds them.
fn params_digest(params: &TableParams) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(MAGIC.as_bytes());
    h.update(TABLE_CONTENT_VERSION.to_le_bytes());
    h.update(serde_json::to_string(params).unwrap_or_default().as_bytes());
    h.finalize().into()
}

/// Where a loaded mesh's table keys are remembered ([`TableKeys`]): the stamp of its file, as
/// recorded, when the mesh is that of the stamp's key. [`load_mesh_file`] gives one.
#[derive(Debug)]
pub struct KeyMemo {
    path: PathBuf,
    stamp: Stamp,
    keys: TableKeys,
}

impl KeyMemo {
    /// The content hash of `mesh`'s table under `params`: the remembered one, else computed and
    /// remembered (the stamp written again; a stamp that cannot be written only costs the next
    /// load the hash).
    pub fn content_hash(&mut self, mesh: &Mesh, params: &TableParams) -> [u8; 32] {
        if let Some(hash) = self.keys.get(params) {
            return hash;
        }
        let hash = content_hash(mesh, params);
        self.keys.insert(params, hash);
        let _ = crate::io::write_atomic(&self.path, &stamp_bytes(&self.stamp, &self.keys));
        hash
    }
}

/// A stamp file's bytes: the stamp, then its table keys.
fn stamp_bytes(stamp: &Stamp, keys: &TableKeys) -> Vec<u8> {
    let mut payload = postcard::to_stdvec(stamp).unwrap_or_default();
    if !keys.0.is_empty() {
        payload.extend(postcard::to_stdvec(keys).unwrap_or_default());
    }
    framed(STAMP_MAGIC, STAMP_FORMAT_VERSION, &payload)
}

/// A file written, renamed or whose times were set within this long before it is looked at
/// is not stamped: two writes within one tick of the file system's clock can leave the same
/// times.
pub const STAMP_SETTLE_SECONDS: i64 = 2;

/// Whether stamps are read: not when `TACTUS_REHASH` is set to anything but `0` (every mesh
/// file is then read and hashed, and its stamp written again).
pub fn stamps_trusted() -> bool {
    std::env::var_os("TACTUS_REHASH").is_none_or(|v| v == "0")
}

/// The file's identity, and its newest time (modification or status change), ns.
#[cfg(unix)]
fn identity(path: &Path) -> Option<(FileIdentity, i128)> {
    use std::os::unix::ffi::OsStrExt;
    use std::os::unix::fs::MetadataExt;
    let canonical = path.canonicalize().ok()?;
    let m = std::fs::metadata(&canonical).ok()?;
    let id = FileIdentity {
        path: canonical.as_os_str().as_bytes().to_vec(),
        len: m.len(),
        modified: (m.mtime(), m.mtime_nsec()),
        changed: (m.ctime(), m.ctime_nsec()),
        inode: m.ino(),
        device: m.dev(),
    };
    let ns = |s: i64, n: i64| i128::from(s) * 1_000_000_000 + i128::from(n);
    let newest = ns(m.mtime(), m.mtime_nsec()).max(ns(m.ctime(), m.ctime_nsec()));
    Some((id, newest))
}

#[cfg(not(unix))]
fn identity(_path: &Path) -> Option<(FileIdentity, i128)> {
    None
}

/// Where the stamp of the mesh file with this canonical path and key extension lives, in `dir`.
fn stamp_path(dir: &Path, model_path: &Path, canonical: &[u8], extension: &str) -> PathBuf {
    let mut h = Sha256::new();
    h.update((canonical.len() as u64).to_le_bytes());
    h.update(canonical);
    h.update(extension.as_bytes());
    let digest: [u8; 32] = h.finalize().into();
    let name = cache_path(model_path, &digest).with_extension("stamp");
    dir.join(name.file_name().unwrap_or_default())
}

/// The key of the mesh file at `model_path` ([`mesh_key`]): from its stamp when `trust` and
/// the stamp's size, times, inode and device are the file's now (and its content version and
/// extension the key's), so that the file is not read; else read and hashed, and the stamp
/// written again if the file was the same before and after the read and neither of its times
/// was within [`STAMP_SETTLE_SECONDS`] of the moment before the read (a later write would then
/// leave a newer time). A damaged or foreign stamp counts as none. A read error is left to the
/// caller's own read.
pub fn file_key(model_path: &Path, trust: bool) -> FileKey {
    file_key_in(&cache_dir(), model_path, trust, STAMP_SETTLE_SECONDS)
}

/// [`file_key`] with the stamps' folder and the settling time given (the tests stamp fresh
/// files).
pub fn file_key_in(stamp_dir: &Path, model_path: &Path, trust: bool, settle_seconds: i64) -> FileKey {
    file_key_memo_in(stamp_dir, model_path, trust, settle_seconds).0
}

/// [`file_key_in`], and where the tables' content hashes of the file's mesh are remembered: its
/// stamp, when the key came from it or it was just written.
fn file_key_memo_in(stamp_dir: &Path, model_path: &Path, trust: bool, settle_seconds: i64) -> (FileKey, Option<KeyMemo>) {
    if MeshFormat::from_path(model_path).is_none() {
        return (FileKey::Unstamped, None);
    }
    let Some((before, newest)) = identity(model_path) else {
        return (FileKey::Unstamped, None);
    };
    // Before the read: a write after this moment leaves a time newer than it.
    let looked_at = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i128);
    let extension = key_extension(model_path);
    let stamp = stamp_path(stamp_dir, model_path, &before.path, &extension);
    if trust && let Some((recorded, keys)) = stamped(&stamp, &before, &extension) {
        let key = recorded.key;
        return (FileKey::Stamped(key), Some(KeyMemo { path: stamp, stamp: recorded, keys }));
    }
    let Ok(bytes) = crate::io::read_capped(model_path, crate::io::MAX_MESH_FILE_BYTES, "mesh file") else {
        return (FileKey::Unstamped, None);
    };
    let key = mesh_key(model_path, &bytes);
    let settled =
        identity(model_path).is_some_and(|(after, _)| after == before) && looked_at - newest >= i128::from(settle_seconds) * 1_000_000_000;
    let mut memo = None;
    if settled {
        // The table keys of a stamp with the same key stay (a file read again although its
        // stamp was good, `TACTUS_REHASH`, or touched without a change): they are functions of
        // the key.
        let keys = read_stamp(&stamp)
            .filter(|(old, _)| old.key == key && old.content_version == MESH_CONTENT_VERSION && old.extension == extension)
            .map(|(_, keys)| keys)
            .unwrap_or_default();
        let recorded = Stamp { file: before, content_version: MESH_CONTENT_VERSION, extension, key };
        // A stamp that cannot be written only costs the next load a read.
        if crate::io::write_atomic(&stamp, &stamp_bytes(&recorded, &keys)).is_ok() {
            memo = Some(KeyMemo { path: stamp, stamp: recorded, keys });
        }
    }
    (FileKey::Read { key, bytes }, memo)
}

/// The stamp at `stamp` and the table keys after it (none where they do not read), if it reads.
fn read_stamp(stamp: &Path) -> Option<(Stamp, TableKeys)> {
    let bytes = crate::io::read_capped(stamp, 1 << 16, "stamp").ok()?;
    let payload = unframed(&bytes, STAMP_MAGIC, STAMP_FORMAT_VERSION, "stamp").ok()?;
    let (recorded, rest) = postcard::take_from_bytes::<Stamp>(payload).ok()?;
    let keys = if rest.is_empty() { TableKeys::default() } else { postcard::from_bytes(rest).unwrap_or_default() };
    Some((recorded, keys))
}

/// The stamp at `stamp` and its table keys, if it records a file of identity `now` and key
/// extension `extension` with this build's content version.
fn stamped(stamp: &Path, now: &FileIdentity, extension: &str) -> Option<(Stamp, TableKeys)> {
    let (recorded, keys) = read_stamp(stamp)?;
    (recorded.file == *now && recorded.content_version == MESH_CONTENT_VERSION && recorded.extension == extension)
        .then_some((recorded, keys))
}

/// Loads the cached table if it is present and valid, otherwise builds it and tries to store it;
/// either way `mesh` ends up with its nearest-vertex grid, read from the same file or built
/// and stored with the table. The table's content hash comes from `memo` where it remembers it
/// (else it is computed, and remembered there; [`LoadedMesh::memo`] is the mesh's). Returns the
/// table, whether it came from the cache, and any warnings.
pub fn load_or_build(
    model_path: &Path,
    mesh: &Mesh,
    params: &TableParams,
    memo: Option<&mut KeyMemo>,
    build: impl FnOnce() -> LookupTable,
) -> (LookupTable, bool, Vec<String>) {
    let hash = match memo {
        Some(memo) => memo.content_hash(mesh, params),
        None => content_hash(mesh, params),
    };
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
        let checked = |(table, grid, version): (LookupTable, Option<NearGrid>, u32)| match table.check(mesh.map(Mesh::vertices)) {
            Ok(()) => Ok((table, grid, version)),
            Err(e) => Err(format!("its content does not check: {e}")),
        };
        let usable =
            read.and_then(|bytes| decode_any(&bytes, hash)).and_then(checked).and_then(|(table, grid, version)| match (mesh, grid) {
                (None, grid) => Ok((table, grid, version)),
                (Some(mesh), Some(grid)) => mesh.install_near_grid(grid).map(|()| (table, mesh.near_grid().cloned(), version)),
                (Some(_), None) => Err("no nearest-vertex grid stored with the table".to_string()),
            });
        match usable {
            Ok((table, grid, version)) => {
                // A file of an older layout is written again in this one (the same table and
                // grid), so that the next load reads it as it is.
                if version != TABLE_FORMAT_VERSION {
                    warnings.extend(store_table(path, hash, &table, grid.as_ref()));
                }
                return (table, true, warnings);
            }
            Err(reason) => warnings.push(format!("{}: cached table ignored and rebuilt: {reason}", path.display())),
        }
    }
    let table = build();
    let grid = mesh.map(Mesh::prepare_near_grid);
    warnings.extend(store_table(path, hash, &table, grid));
    (table, false, warnings)
}

/// Writes the cache file of `table` and `grid` at `path` in this build's format; the warning
/// if it could not.
fn store_table(path: &Path, hash: &[u8; 32], table: &LookupTable, grid: Option<&NearGrid>) -> Option<String> {
    match encode(hash, table, grid) {
        Ok(bytes) => crate::io::write_atomic(path, &bytes)
            .err()
            .map(|e| format!("{}: could not store the table cache in format {TABLE_FORMAT_VERSION}: {e}", path.display())),
        Err(e) => Some(format!("could not encode the table cache: {e}")),
    }
}

/// The bytes of a cache file holding `table` for content hash `hash`: header, checksum of the
/// payload, payload (postcard).
pub fn encode(hash: &[u8; 32], table: &LookupTable, grid: Option<&NearGrid>) -> Result<Vec<u8>, String> {
    encode_version(TABLE_FORMAT_VERSION, hash, table, grid)
}

/// [`encode`] with another format version written in the header (to test old files).
pub fn encode_version(version: u32, hash: &[u8; 32], table: &LookupTable, grid: Option<&NearGrid>) -> Result<Vec<u8>, String> {
    let entries = raw_entries::to_bytes(&table.entries);
    let payload = postcard::to_stdvec(&CachePayloadRef { hash, entries: &entries, grid }).map_err(|e| e.to_string())?;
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

/// The bytes of a cache file of format 6 (a varint per number, a SHA-256 checksum), as the
/// builds before format 7 wrote it: for the tests and the fuzzer of the upgrade.
#[doc(hidden)]
pub fn encode_format_6(hash: &[u8; 32], table: &LookupTable, grid: Option<&NearGrid>) -> Result<Vec<u8>, String> {
    let payload = postcard::to_stdvec(&CachePayloadV6 { hash: *hash, table: table.clone(), grid: grid.map(NearGridV6::of) })
        .map_err(|e| e.to_string())?;
    Ok(framed(MAGIC, 6, &payload))
}

/// Reads a cache file's bytes: the table and the grid stored with it if the header, the
/// checksum and the content hash all match, else why not (a sentence for the rebuild warning).
pub fn decode(bytes: &[u8], hash: &[u8; 32]) -> Result<(LookupTable, Option<NearGrid>), String> {
    decode_any(bytes, hash).map(|(table, grid, _)| (table, grid))
}

/// [`decode`], of this build's format, of format 6 (the same table and grid, as varints under a
/// SHA-256 checksum) or of format 5 (its grid upgraded), with the version read.
fn decode_any(bytes: &[u8], hash: &[u8; 32]) -> Result<(LookupTable, Option<NearGrid>, u32), String> {
    let (version, payload) = unframed_of(bytes, MAGIC, &TABLE_FORMATS_READ, "table")?;
    let corrupt = |e: postcard::Error| format!("corrupt payload ({e})");
    let (file_hash, table, grid) = if version == TABLE_FORMAT_VERSION {
        let file: CachePayload = postcard::from_bytes(payload).map_err(corrupt)?;
        (file.hash, LookupTable::new(raw_entries::of_bytes(file.entries).map_err(|e| format!("corrupt payload: {e}"))?), file.grid)
    } else if version == 6 {
        let file: CachePayloadV6 = postcard::from_bytes(payload).map_err(corrupt)?;
        (file.hash, file.table, file.grid.map(NearGridV6::into_grid).transpose()?)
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
    use crate::recognition::table::TableEntry;
    use crate::trace::Site;
    use nalgebra::Vector3;

    /// The icosphere the tests store tables and grids of, as a load gets it (no grid yet).
    fn ball() -> Mesh {
        crate::geometry::mesh::test_shapes::icosphere(30.0, 12)
    }

    /// The content hash of [`ball`]'s table under the default parameters, and its grid.
    fn ball_hash_and_grid() -> ([u8; 32], NearGrid) {
        let mesh = ball();
        (content_hash(&mesh, &TableParams::default()), mesh.prepare_near_grid().clone())
    }

    /// A table of 20 of [`ball`]'s vertices (so that it checks against that mesh,
    /// [`LookupTable::check`]).
    fn table() -> LookupTable {
        let ball = ball();
        let e = |i: u32| super::super::table::TableEntry {
            site: Site::Vertex(i),
            point: ball.vertex(i),
            normal: Vector3::z(),
            k1: 0.1,
            k2: 0.05 * i as f64,
            dir1: Vector3::x(),
        };
        LookupTable::new((0..20).map(e).collect())
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = crate::io::test_scratch(&format!("cache-{name}"));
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

    /// A file that passes its checksum but whose entries no build writes (crafted, or from a
    /// faulty build) is not trusted: it is rebuilt with a warning naming the entry, and the
    /// rebuilt file replaces it.
    #[test]
    fn a_table_whose_entries_do_not_check_against_the_mesh_is_rebuilt() {
        let path = scratch("entries");
        let (hash, grid) = ball_hash_and_grid();
        type Tamper<'a> = &'a dyn Fn(&mut TableEntry);
        let cases: [(Tamper, &str); 3] = [
            (&|e| e.k1 = f64::NAN, "table entry 7: a number that is not finite"),
            (&|e| e.point.z += 1.0, "table entry 7: the point of vertex 7 is not that vertex's"),
            (&|e| e.site = Site::Vertex(1_000_000), "table entry 7: vertex 1000000, but the mesh has 1442 vertices"),
        ];
        for (tamper, reason) in cases {
            let mut entries = table().entries;
            tamper(&mut entries[7]);
            std::fs::write(&path, encode(&hash, &LookupTable::new(entries), Some(&grid)).unwrap()).unwrap();
            let fresh = ball();
            let mut rebuilt = false;
            let (t, cached, w) = load_or_build_at(&path, &hash, Some(&fresh), || {
                rebuilt = true;
                table()
            });
            assert!(rebuilt && !cached && t == table(), "{reason}");
            assert!(
                w.len() == 1 && w[0].contains("cached table ignored and rebuilt: its content does not check") && w[0].contains(reason),
                "{w:?}"
            );
            let (again, cached, w) = load_or_build_at(&path, &hash, Some(&fresh), || panic!("the rebuilt file must read back"));
            assert!(cached && w.is_empty() && again == table(), "{w:?}");
        }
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
        let (hash, grid) = ball_hash_and_grid();
        assert!(grid.is_shared());
        let old = encode_format_5(&hash, &table(), Some(&grid)).unwrap();
        std::fs::write(&path, &old).unwrap();
        let fresh = ball();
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
        let fresh = ball();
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
    fn a_stamp_remembers_its_tables_content_hashes_and_a_load_takes_them_from_there() {
        let dir = scratch("memo").parent().unwrap().to_path_buf();
        let (obj, bytes) = obj_file(&dir);
        let stamps = dir.join("stamps");
        let (mesh, _) = Mesh::from_file_bytes(&obj, &bytes).unwrap();
        let params = TableParams::default();
        let hash = content_hash(&mesh, &params);
        // Hashed and stamped: the stamp knows no table yet, and learns this one's.
        let (FileKey::Read { .. }, Some(mut memo)) = file_key_memo_in(&stamps, &obj, true, 0) else { panic!("not stamped") };
        assert_eq!(memo.keys, TableKeys::default());
        assert_eq!(memo.content_hash(&mesh, &params), hash);
        // Stamped: the hash is the remembered one, not computed again (another mesh gets it).
        let (FileKey::Stamped(_), Some(mut memo)) = file_key_memo_in(&stamps, &obj, true, 0) else { panic!("not stamped") };
        assert_eq!(memo.keys.get(&params), Some(hash));
        let other = crate::geometry::mesh::test_shapes::icosphere(12.0, 2);
        assert_eq!(memo.content_hash(&other, &params), hash);
        // Other parameters are hashed and remembered beside them, the latest first, up to a few.
        let mut more = params.clone();
        more.spacing_mm += 1.0;
        assert_eq!(memo.content_hash(&mesh, &more), content_hash(&mesh, &more));
        let (_, Some(memo)) = file_key_memo_in(&stamps, &obj, true, 0) else { panic!("not stamped") };
        assert_eq!((memo.keys.get(&params), memo.keys.get(&more)), (Some(hash), Some(content_hash(&mesh, &more))));
        // Read and hashed again although the stamp was good (`TACTUS_REHASH`): the same key,
        // so the stamp written again keeps what it remembered.
        let (FileKey::Read { .. }, Some(again)) = file_key_memo_in(&stamps, &obj, false, 0) else { panic!("not stamped") };
        assert_eq!(again.keys, memo.keys);
        // The file changed: nothing remembered for its old content stays.
        std::fs::write(&obj, [bytes.as_slice(), b"v 9 9 9\n"].concat()).unwrap();
        let (FileKey::Read { .. }, Some(changed)) = file_key_memo_in(&stamps, &obj, true, 0) else { panic!("not stamped") };
        assert_eq!(changed.keys, TableKeys::default());
        std::fs::write(&obj, &bytes).unwrap();
        let (_, Some(memo)) = file_key_memo_in(&stamps, &obj, true, 0) else { panic!("not stamped") };
        let mut memo = memo;
        memo.content_hash(&mesh, &params);
        memo.content_hash(&mesh, &more);
        let mut keys = memo.keys.clone();
        for k in 0..2 * TABLE_KEYS_KEPT {
            let mut p = params.clone();
            p.spacing_mm += 10.0 + k as f64;
            keys.insert(&p, [k as u8; 32]);
        }
        assert_eq!(keys.0.len(), TABLE_KEYS_KEPT);
        assert!(keys.get(&params).is_none());
        // The stamp reads as before for a build that knows no table keys (postcard stops at the
        // end of the stamp), and damaged table keys count as none.
        let stamp = stamps_in(&stamps).pop().unwrap();
        let bytes = std::fs::read(&stamp).unwrap();
        let payload = unframed(&bytes, STAMP_MAGIC, STAMP_FORMAT_VERSION, "stamp").unwrap();
        let recorded: Stamp = postcard::from_bytes(payload).unwrap();
        assert_eq!(recorded.key, memo.stamp.key);
        let mut damaged = postcard::to_stdvec(&recorded).unwrap();
        damaged.extend_from_slice(&[0xff; 5]);
        std::fs::write(&stamp, framed(STAMP_MAGIC, STAMP_FORMAT_VERSION, &damaged)).unwrap();
        let (FileKey::Stamped(_), Some(memo)) = file_key_memo_in(&stamps, &obj, true, 0) else { panic!("not stamped") };
        assert_eq!(memo.keys, TableKeys::default());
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

    /// The content hash fed a buffer at a time is the one of the numbers fed one by one (what
    /// the builds before named their tables by): no table is built again for it.
    #[test]
    fn the_content_hash_is_that_of_the_numbers_fed_one_by_one() {
        for mesh in [ball(), crate::geometry::mesh::test_shapes::icosphere(10.0, 1)] {
            let params = TableParams::default();
            let mut h = Sha256::new();
            h.update(MAGIC.as_bytes());
            h.update(TABLE_CONTENT_VERSION.to_le_bytes());
            for p in mesh.vertices().iter() {
                for k in 0..3 {
                    h.update(p[k].to_le_bytes());
                }
            }
            for t in mesh.triangles().iter() {
                for k in t {
                    h.update(k.to_le_bytes());
                }
            }
            h.update(serde_json::to_string(&params).unwrap().as_bytes());
            let one_by_one: [u8; 32] = h.finalize().into();
            assert_eq!(content_hash(&mesh, &params), one_by_one);
        }
    }

    fn stamps_in(dir: &Path) -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
            .map(|rd| rd.filter_map(Result::ok).map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "stamp")).collect())
            .unwrap_or_default();
        v.sort();
        v
    }

    /// A mesh file is read and hashed until a stamp of its size, times, inode and device is
    /// kept; then its key comes from the stamp, until any of those changes. A file changed
    /// within the settling time is not stamped, nor is one whose stamp is not trusted read.
    #[test]
    fn a_stamped_mesh_file_is_not_read_again_until_it_changes() {
        let dir = scratch("stamp").parent().unwrap().to_path_buf();
        let (obj, bytes) = obj_file(&dir);
        let stamps = dir.join("stamps");
        let key = mesh_key(&obj, &bytes);
        let read = |trust: bool, settle: i64| match file_key_in(&stamps, &obj, trust, settle) {
            FileKey::Read { key, bytes } => Some((key, bytes)),
            FileKey::Stamped(key) => {
                assert!(trust, "a stamp was used without trust");
                assert_eq!(key, mesh_key(&obj, &std::fs::read(&obj).unwrap()), "a stamp gave a stale key");
                None
            }
            FileKey::Unstamped => panic!("a Unix file could not be stamped"),
        };
        // Just written: hashed, and not stamped within the settling time.
        assert_eq!(read(true, 3600), Some((key, bytes.clone())));
        assert!(stamps_in(&stamps).is_empty());
        // Settled: stamped once, then taken from the stamp; not when stamps are not trusted.
        assert_eq!(read(true, 0), Some((key, bytes.clone())));
        assert_eq!(stamps_in(&stamps).len(), 1);
        assert_eq!(read(true, 0), None);
        assert_eq!(read(false, 0), Some((key, bytes.clone())));
        assert_eq!(read(true, 0), None);

        // The same length, another byte, and the modification time set back: the change time
        // still tells (after a tick of the file system's clock, which the settling time covers).
        std::thread::sleep(std::time::Duration::from_millis(30));
        let modified = std::fs::metadata(&obj).unwrap().modified().unwrap();
        let mut edited = bytes.clone();
        let at = edited.iter().position(|&b| b == b'1').unwrap();
        edited[at] = b'2';
        std::fs::write(&obj, &edited).unwrap();
        std::fs::File::options().write(true).open(&obj).unwrap().set_modified(modified).unwrap();
        assert_eq!(std::fs::metadata(&obj).unwrap().len(), bytes.len() as u64);
        let other = mesh_key(&obj, &edited);
        assert_ne!(other, key);
        assert_eq!(read(true, 0), Some((other, edited.clone())));
        assert_eq!(read(true, 0), None);

        // A damaged or foreign stamp counts as none, and is written again.
        let stamp = stamps_in(&stamps).pop().unwrap();
        let mut bad = std::fs::read(&stamp).unwrap();
        let last = bad.len() - 1;
        bad[last] ^= 1;
        std::fs::write(&stamp, &bad).unwrap();
        assert_eq!(read(true, 0), Some((other, edited.clone())));
        std::fs::write(&stamp, encode(&[0; 32], &table(), None).unwrap()).unwrap();
        assert_eq!(read(true, 0), Some((other, edited.clone())));
        assert_eq!(read(true, 0), None);

        // A copy elsewhere is another file with its own stamp.
        let copy = dir.join("copy.obj");
        std::fs::copy(&obj, &copy).unwrap();
        assert!(matches!(file_key_in(&stamps, &copy, true, 0), FileKey::Read { key, .. } if key == other));
        assert!(matches!(file_key_in(&stamps, &copy, true, 0), FileKey::Stamped(key) if key == other));
        assert_eq!(stamps_in(&stamps).len(), 2);
        // A file that is not there, or whose extension names no mesh format, is left to the
        // caller's read, which names the error.
        assert!(matches!(file_key_in(&stamps, &dir.join("gone.obj"), true, 0), FileKey::Unstamped));
        std::os::unix::fs::symlink(&copy, dir.join("copy.txt")).unwrap();
        assert!(matches!(file_key_in(&stamps, &dir.join("copy.txt"), true, 0), FileKey::Unstamped));
        // Another name of the same file with another extension is another key (another
        // parser), with its own stamp; the first one's stamp is not taken for it.
        let as_stl = dir.join("copy.stl");
        std::os::unix::fs::symlink(&copy, &as_stl).unwrap();
        let stl_key = mesh_key(&as_stl, &edited);
        assert_ne!(stl_key, other);
        assert!(matches!(file_key_in(&stamps, &as_stl, true, 0), FileKey::Read { key, .. } if key == stl_key));
        assert!(matches!(file_key_in(&stamps, &as_stl, true, 0), FileKey::Stamped(key) if key == stl_key));
        assert!(matches!(file_key_in(&stamps, &copy, true, 0), FileKey::Stamped(key) if key == other));
        assert_eq!(stamps_in(&stamps).len(), 3);

        // A stamp written by a build of another content version is not taken: its key was
        // computed by other rules.
        use std::os::unix::ffi::OsStrExt;
        let canonical = copy.canonicalize().unwrap().as_os_str().as_bytes().to_vec();
        let stamp = stamps_in(&stamps).into_iter().find(|p| {
            let bytes = std::fs::read(p).unwrap();
            let recorded: Stamp = postcard::from_bytes(unframed(&bytes, STAMP_MAGIC, STAMP_FORMAT_VERSION, "stamp").unwrap()).unwrap();
            recorded.file.path == canonical && recorded.extension == "obj"
        });
        let stamp = stamp.expect("the copy's stamp");
        let bytes = std::fs::read(&stamp).unwrap();
        let mut recorded: Stamp = postcard::from_bytes(unframed(&bytes, STAMP_MAGIC, STAMP_FORMAT_VERSION, "stamp").unwrap()).unwrap();
        recorded.content_version = MESH_CONTENT_VERSION + 1;
        recorded.key = [9; 32];
        std::fs::write(&stamp, framed(STAMP_MAGIC, STAMP_FORMAT_VERSION, &postcard::to_stdvec(&recorded).unwrap())).unwrap();
        assert!(matches!(file_key_in(&stamps, &copy, true, 0), FileKey::Read { key, .. } if key == other));
        assert!(matches!(file_key_in(&stamps, &copy, true, 0), FileKey::Stamped(key) if key == other));
    }

    /// Table files of the formats before the xxh3 checksums (6) are read as they are and written
    /// again in this build's format, with no warning and no rebuild; a stored mesh of format 1
    /// (positions in f64, before their rounding) is ignored with its reason and built again.
    #[test]
    fn older_table_formats_are_read_and_written_again_and_an_older_stored_mesh_is_rebuilt() {
        let path = scratch("format-6");
        let (hash, grid) = ball_hash_and_grid();
        let old = encode_format_6(&hash, &table(), Some(&grid)).unwrap();
        std::fs::write(&path, &old).unwrap();
        let fresh = ball();
        let (t, cached, w) = load_or_build_at(&path, &hash, Some(&fresh), || panic!("rebuilt"));
        assert!(cached && w.is_empty(), "{w:?}");
        assert_eq!(t, table());
        assert_eq!(fresh.near_grid(), Some(&grid));
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(unframed_of(&bytes, MAGIC, &[TABLE_FORMAT_VERSION], "table").unwrap().0, TABLE_FORMAT_VERSION);
        assert_eq!(decode(&bytes, &hash).unwrap(), (table(), Some(grid)));
        let mut flipped = old.clone();
        let last = flipped.len() - 1;
        flipped[last] ^= 1;
        assert!(decode(&flipped, &hash).unwrap_err().contains("SHA-256 of"), "an old file's checksum is still checked");

        let dir = path.parent().unwrap();
        let (obj, obj_bytes) = obj_file(dir);
        let key = mesh_key(&obj, &obj_bytes);
        let (mesh, warnings) = Mesh::from_file_bytes(&obj, &obj_bytes).unwrap();
        let stored = dir.join("ball.mesh");
        let old = encode_mesh_version(1, &key, &mesh, &warnings);
        std::fs::write(&stored, &old).unwrap();
        let (again, warnings_again, cached, w) = load_mesh_at(&stored, &key, || Mesh::from_file_bytes(&obj, &obj_bytes)).unwrap();
        assert!(!cached && warnings_again == warnings, "{w:?}");
        assert_eq!(w, [format!("{}: cached mesh ignored and rebuilt: format version 1 (this build writes 3)", stored.display())]);
        assert_eq!(again.vertices(), mesh.vertices());
        let bytes = std::fs::read(&stored).unwrap();
        assert_eq!(bytes, encode_mesh(&key, &mesh, &warnings));
        assert_eq!(bytes.len() + 16, old.len());
    }

    /// The entries' byte records keep every bit of every number (NaN payloads, -0.0, both
    /// kinds of site), and a record with an unknown tag, nonzero padding or a partial length
    /// is refused with its number.
    #[test]
    fn table_entries_read_back_bit_for_bit_and_a_bad_record_is_named() {
        let mut entries = table().entries;
        entries[3].site = Site::Uv { u: -0.0, v: f64::from_bits(0x7ff8_0000_dead_beef) };
        entries[4].k1 = f64::NEG_INFINITY;
        entries[5].site = Site::Vertex(u32::MAX);
        let bits = |es: &[TableEntry]| -> Vec<u64> {
            es.iter()
                .flat_map(|e| {
                    let site = match e.site {
                        Site::Uv { u, v } => [0, u.to_bits(), v.to_bits()],
                        Site::Vertex(i) => [1, u64::from(i), 0],
                    };
                    site.into_iter().chain([e.point.x, e.normal.y, e.k1, e.k2, e.dir1.z].map(f64::to_bits))
                })
                .collect()
        };
        let bytes = encode(&[1; 32], &LookupTable::new(entries.clone()), None).unwrap();
        let (back, _) = decode(&bytes, &[1; 32]).unwrap();
        assert_eq!(bits(&back.entries), bits(&entries));

        let raw = |records: &[u8]| postcard::to_stdvec(&CachePayloadRef { hash: &[1; 32], entries: records, grid: None }).unwrap();
        let good = raw_entries::to_bytes(&entries);
        let mut tag = good.clone();
        tag[2 * raw_entries::SIZE] = 7;
        let mut padding = good.clone();
        padding[5 * raw_entries::SIZE + 9] = 1;
        let cut = good[..good.len() - 2].to_vec();
        for (bad, reason) in [
            (tag, "table entry 2: site tag 7"),
            (padding, "table entry 5: a vertex site with nonzero padding"),
            (cut, "not a whole number of 105-byte entries"),
        ] {
            let e = decode(&framed(MAGIC, TABLE_FORMAT_VERSION, &raw(&bad)), &[1; 32]).unwrap_err();
            assert!(e.contains(reason), "{e}");
        }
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
