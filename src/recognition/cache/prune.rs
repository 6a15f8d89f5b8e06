//! What a cache folder holds that no load will read again, and its removal (`tactus cache
//! prune`).
//!
//! The folder grows: every edited mesh file, every content version and every database leaves
//! its stored mesh, table and stamp behind under names no later load asks for. A prune judges
//! each file by its name and header alone (a stamp is read whole: it is small):
//!
//! - removed: a stamp whose file is gone or has changed since, a damaged stamp, one of an
//!   older content version; a table or stored mesh of a format this build neither reads nor
//!   upgrades; a temporary file left by a write that did not finish, an hour after it was
//!   last written;
//! - with the databases still in use given ([`files_in_use`]): also every table, stored mesh
//!   and stamp that none of their files uses;
//! - left alone: anything whose name or header is not this build's own (another program's
//!   file, a newer build's format), and temporary files younger than an hour (a write may be
//!   under way).
//!
//! Only regular files directly in the folder are looked at; nothing is followed or recursed
//! into. A corrupt file of a readable format is kept: its next load finds it corrupt, says so
//! and rebuilds it (a prune does not read whole tables to check them).

use std::collections::HashSet;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use serde::Serialize;

use super::{
    CacheHeader, MAGIC, MESH_CONTENT_VERSION, MESH_FORMATS_READ, MESH_MAGIC, STAMP_FORMAT_VERSION, STAMP_MAGIC, Stamp, TABLE_FORMATS_READ,
    content_hash, decode_mesh_any, identity, key_extension, mesh_key, stamp_path, stamped, unframed,
};
use crate::geometry::mesh::{Mesh, MeshError};
use crate::geometry::mesh_io::MeshFormat;
use crate::recognition::table::TableParams;

/// A temporary file of an unfinished write is removed only this long after it was last
/// written: before, a write may still be under way.
pub const TEMPORARY_GRACE: Duration = Duration::from_secs(3600);

/// One file a prune removed (or would remove), or left alone, and why.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct PrunedFile {
    /// Its path.
    pub path: PathBuf,
    /// `"table"`, `"mesh"`, `"stamp"`, `"temporary"` or `"other"`.
    pub kind: &'static str,
    /// Its size, bytes.
    pub bytes: u64,
    /// Why it was removed or left alone.
    pub reason: String,
}

/// What a prune did ([`prune`]).
#[derive(Clone, Debug, Default, Serialize)]
pub struct PruneReport {
    /// The folder.
    pub folder: PathBuf,
    /// Whether nothing was removed (the files that would have been are listed in `removed`).
    pub dry_run: bool,
    /// The files removed (or that a real run would remove), by path.
    pub removed: Vec<PrunedFile>,
    /// The cache files kept: their number.
    pub kept: usize,
    /// The cache files kept: their bytes.
    pub kept_bytes: u64,
    /// The files left alone as not this build's to judge, by path.
    pub left_alone: Vec<PrunedFile>,
    /// Files that were to be removed and could not be, with the error.
    pub failed: Vec<(PathBuf, String)>,
}

impl PruneReport {
    /// The bytes removed (or that a real run would remove).
    pub fn removed_bytes(&self) -> u64 {
        self.removed.iter().map(|f| f.bytes).sum()
    }
}

/// The cache files, in `dir`, that a load of the model file at `model_path` reads: its stamp,
/// its stored mesh and its table under each of `params` (none for a closed form). The stored
/// mesh is read (or, without one, the mesh file parsed) to find the tables' content hash.
/// Writes nothing. An error names the mesh file that could not be read or parsed.
pub fn files_in_use(dir: &Path, model_path: &Path, params: &[TableParams]) -> Result<Vec<PathBuf>, MeshError> {
    if MeshFormat::from_path(model_path).is_none() {
        return Ok(Vec::new());
    }
    let in_dir = |p: PathBuf| dir.join(p.file_name().unwrap_or_default());
    let extension = key_extension(model_path);
    let mut files = Vec::new();
    let mut key = None;
    if let Some((now, _)) = identity(model_path) {
        let stamp = stamp_path(dir, model_path, &now.path, &extension);
        key = stamped(&stamp, &now, &extension).map(|(recorded, _)| recorded.key);
        // Kept even when stale: the next load writes it again under this name.
        files.push(stamp);
    }
    let mut bytes = None;
    let key = match key {
        Some(key) => key,
        None => {
            let read = Mesh::read_file(model_path)?;
            let key = mesh_key(model_path, &read);
            bytes = Some(read);
            key
        }
    };
    let stored = in_dir(super::mesh_cache_path(model_path, &key));
    let from_store = crate::io::read_capped(&stored, crate::io::MAX_CACHE_FILE_BYTES, "mesh cache")
        .ok()
        .and_then(|b| decode_mesh_any(&b, &key).ok())
        .map(|(mesh, _, _)| mesh);
    let mesh = match from_store {
        Some(mesh) => mesh,
        None => {
            let read = match bytes {
                Some(b) => b,
                None => Mesh::read_file(model_path)?,
            };
            Mesh::from_file_bytes(model_path, &read)?.0
        }
    };
    files.push(stored);
    for p in params {
        files.push(in_dir(super::cache_path(model_path, &content_hash(&mesh, p))));
    }
    Ok(files)
}

/// Removes from `dir` what no load will read again (see the module documentation); with
/// `keep` (file names in `dir`, from [`files_in_use`]), also every table, stored mesh and
/// stamp not named in it. With `dry_run`, removes nothing and reports what it would remove. A
/// missing folder has nothing to prune; a folder that cannot be listed is an error.
pub fn prune(dir: &Path, keep: Option<&HashSet<OsString>>, dry_run: bool) -> std::io::Result<PruneReport> {
    prune_at(dir, keep, dry_run, SystemTime::now())
}

/// [`prune`] as if it were `now` (the tests age temporary files).
pub fn prune_at(dir: &Path, keep: Option<&HashSet<OsString>>, dry_run: bool, now: SystemTime) -> std::io::Result<PruneReport> {
    let mut report = PruneReport { folder: dir.to_owned(), dry_run, ..PruneReport::default() };
    let listing = match std::fs::read_dir(dir) {
        Ok(l) => l,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(report),
        Err(e) => return Err(e),
    };
    let mut files: Vec<(PathBuf, std::fs::Metadata)> = Vec::new();
    for entry in listing {
        let entry = entry?;
        // Not followed: a link is judged as what it is, and only regular files are ours.
        if let Ok(meta) = std::fs::symlink_metadata(entry.path())
            && meta.is_file()
        {
            files.push((entry.path(), meta));
        }
    }
    files.sort_by(|a, b| a.0.cmp(&b.0));
    for (path, meta) in files {
        let name = path.file_name().map(OsString::from).unwrap_or_default();
        let (kind, verdict) = judge(&path, &name, &meta, keep, now);
        let file = |reason: String| PrunedFile { path: path.clone(), kind, bytes: meta.len(), reason };
        match verdict {
            Verdict::Keep => {
                report.kept += 1;
                report.kept_bytes += meta.len();
            }
            Verdict::Leave(reason) => report.left_alone.push(file(reason)),
            Verdict::Remove(reason) => {
                if !dry_run && let Err(e) = std::fs::remove_file(&path) {
                    report.failed.push((path.clone(), e.to_string()));
                    continue;
                }
                report.removed.push(file(reason));
            }
        }
    }
    Ok(report)
}

/// What a prune does with one file.
#[derive(Debug, PartialEq)]
enum Verdict {
    Keep,
    Remove(String),
    Leave(String),
}

/// The kind of cache file a name is (`STEM-` sixteen hex digits `.table`, `.mesh` or
/// `.stamp`), if it is one.
fn cache_kind(name: &str) -> Option<&'static str> {
    let (stem, ext) = name.rsplit_once('.')?;
    let kind = match ext {
        "table" => "table",
        "mesh" => "mesh",
        "stamp" => "stamp",
        _ => return None,
    };
    let (_, hex) = stem.rsplit_once('-')?;
    (hex.len() == 16 && hex.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))).then_some(kind)
}

/// Whether a name is that of a temporary file written beside a cache file
/// ([`crate::io::temp_path_beside`]: `.NAME.PID.N.NANOS.tmp`).
fn is_temporary(name: &str) -> bool {
    let Some(inner) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) else {
        return false;
    };
    let mut parts = inner.rsplitn(4, '.');
    let numbers = (0..3).all(|_| parts.next().is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit())));
    numbers && parts.next().is_some_and(|target| cache_kind(target).is_some())
}

/// The kind of `path` and what to do with it.
fn judge(
    path: &Path,
    name: &OsString,
    meta: &std::fs::Metadata,
    keep: Option<&HashSet<OsString>>,
    now: SystemTime,
) -> (&'static str, Verdict) {
    let Some(text) = name.to_str() else {
        return ("other", Verdict::Leave("not a tactus cache file name".into()));
    };
    if is_temporary(text) {
        let age = meta.modified().ok().and_then(|m| now.duration_since(m).ok()).unwrap_or_default();
        let verdict = if age >= TEMPORARY_GRACE {
            Verdict::Remove(format!("a temporary file of a write that did not finish, last written {} h ago", age.as_secs() / 3600))
        } else {
            Verdict::Leave(format!("a temporary file written {} s ago: a write may be under way", age.as_secs()))
        };
        return ("temporary", verdict);
    }
    let Some(kind) = cache_kind(text) else {
        return ("other", Verdict::Leave("not a tactus cache file name".into()));
    };
    let unused = || keep.is_some_and(|k| !k.contains(name));
    let verdict = match kind {
        "stamp" => judge_stamp(path, unused()),
        _ => judge_stored(path, kind, unused()),
    };
    (kind, verdict)
}

/// The header of a cache file, if its first bytes read as one.
fn header(path: &Path) -> Option<CacheHeader> {
    use std::io::Read;
    let mut head = Vec::with_capacity(64);
    std::fs::File::open(path).ok()?.take(64).read_to_end(&mut head).ok()?;
    header_of(&head)
}

/// The header at the start of `bytes`, if they start with one.
fn header_of(bytes: &[u8]) -> Option<CacheHeader> {
    postcard::take_from_bytes::<CacheHeader>(bytes).ok().map(|(h, _)| h)
}

/// A header's verdict where it decides one: another program's file, a newer build's, a format
/// this build does not read.
fn judge_header(h: Option<CacheHeader>, kind: &str, magic: &str, read: &[u32]) -> Option<Verdict> {
    let Some(h) = h else {
        return Some(Verdict::Leave("its header does not read as a tactus cache file's".into()));
    };
    let newest = read.first().copied().unwrap_or(0);
    if h.magic != magic {
        Some(Verdict::Leave(format!("not a tactus {kind} file")))
    } else if h.version > newest {
        Some(Verdict::Leave(format!("format {}, newer than this build's {newest}: a newer build's", h.version)))
    } else if !read.contains(&h.version) {
        Some(Verdict::Remove(format!("format {}, which this build does not read: no load opens it", h.version)))
    } else {
        None
    }
}

/// A table's or stored mesh's verdict.
fn judge_stored(path: &Path, kind: &str, unused: bool) -> Verdict {
    let (magic, read): (&str, &[u32]) = if kind == "table" { (MAGIC, &TABLE_FORMATS_READ) } else { (MESH_MAGIC, &MESH_FORMATS_READ) };
    if let Some(v) = judge_header(header(path), kind, magic, read) {
        return v;
    }
    if unused { Verdict::Remove("not used by the kept databases".into()) } else { Verdict::Keep }
}

/// A stamp's verdict (a stamp is small: it is read whole, once).
fn judge_stamp(path: &Path, unused: bool) -> Verdict {
    let bytes = crate::io::read_capped(path, 1 << 16, "stamp");
    let head = bytes.as_deref().ok().and_then(header_of);
    if let Some(v) = judge_header(head, "stamp", STAMP_MAGIC, &[STAMP_FORMAT_VERSION]) {
        return v;
    }
    let stamp = bytes.map_err(|e| e.to_string()).and_then(|bytes| {
        let payload = unframed(&bytes, STAMP_MAGIC, STAMP_FORMAT_VERSION, "stamp")?;
        postcard::from_bytes::<Stamp>(payload).map_err(|e| format!("corrupt payload ({e})"))
    });
    let stamp = match stamp {
        Ok(s) => s,
        Err(reason) => return Verdict::Remove(format!("damaged ({reason}): a load takes it for none")),
    };
    if stamp.content_version > MESH_CONTENT_VERSION {
        return Verdict::Leave(format!("of content version {}, a newer build's", stamp.content_version));
    }
    if stamp.content_version < MESH_CONTENT_VERSION {
        return Verdict::Remove(format!("of content version {}: no load takes it", stamp.content_version));
    }
    let Some(file) = recorded_path(&stamp.file.path) else {
        return Verdict::Leave("it names a path this system cannot read".into());
    };
    if std::fs::symlink_metadata(&file).is_err_and(|e| e.kind() == std::io::ErrorKind::NotFound) {
        return Verdict::Remove(format!("the file it stamps, {}, is gone", file.display()));
    }
    if identity(&file).is_some_and(|(now, _)| now != stamp.file) {
        return Verdict::Remove(format!("stale: {} changed since it was stamped (its next load stamps it again)", file.display()));
    }
    if unused { Verdict::Remove("not used by the kept databases".into()) } else { Verdict::Keep }
}

/// The path a stamp records (the canonical path's bytes).
#[cfg(unix)]
fn recorded_path(bytes: &[u8]) -> Option<PathBuf> {
    use std::os::unix::ffi::OsStrExt;
    Some(PathBuf::from(std::ffi::OsStr::from_bytes(bytes)))
}

#[cfg(not(unix))]
fn recorded_path(_bytes: &[u8]) -> Option<PathBuf> {
    None
}

#[cfg(all(test, unix))]
mod tests {
    use super::super::{FileKey, cache_path, encode, encode_version, file_key_in, framed, load_mesh_at, mesh_cache_path};
    use super::*;
    use crate::recognition::table::LookupTable;

    /// A scratch folder removed when dropped.
    struct Scratch(PathBuf);

    impl Scratch {
        fn new(name: &str) -> Scratch {
            let dir = crate::io::test_scratch(&format!("prune-{name}"));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(dir.join("cache")).unwrap();
            std::fs::create_dir_all(dir.join("meshes")).unwrap();
            Scratch(dir)
        }
        fn cache(&self) -> PathBuf {
            self.0.join("cache")
        }
        fn mesh(&self, name: &str, lift: f64) -> PathBuf {
            let p = self.0.join("meshes").join(name);
            let obj = format!("v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 {}\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n", 10.0 + lift);
            std::fs::write(&p, obj).unwrap();
            p
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// Caches `model` as a load would: its stamp (settled at once), its stored mesh and its
    /// table under the default parameters. Returns the three paths.
    fn cache_model(cache: &Path, model: &Path) -> Vec<PathBuf> {
        let key = match file_key_in(cache, model, true, 0) {
            FileKey::Read { key, .. } | FileKey::Stamped(key) => key,
            FileKey::Unstamped => panic!("a file on a Unix file system is stamped"),
        };
        let stored = cache.join(mesh_cache_path(model, &key).file_name().unwrap());
        let bytes = std::fs::read(model).unwrap();
        let (mesh, ..) = load_mesh_at(&stored, &key, || Mesh::from_file_bytes(model, &bytes)).unwrap();
        let hash = content_hash(&mesh, &TableParams::default());
        let table = cache.join(cache_path(model, &hash).file_name().unwrap());
        std::fs::write(&table, encode(&hash, &LookupTable::new(Vec::new()), None).unwrap()).unwrap();
        let stamp = files_in_use(cache, model, &[]).unwrap()[0].clone();
        assert!(stamp.exists(), "the stamp is written");
        vec![stamp, stored, table]
    }

    fn names(files: &[PrunedFile]) -> Vec<String> {
        files.iter().map(|f| f.path.file_name().unwrap().to_string_lossy().into_owned()).collect()
    }

    fn reason_of<'a>(report: &'a PruneReport, path: &Path) -> &'a str {
        &report.removed.iter().find(|f| f.path == path).unwrap_or_else(|| panic!("{} is not removed: {report:#?}", path.display())).reason
    }

    #[test]
    fn files_in_use_are_the_stamp_the_stored_mesh_and_the_table_a_load_reads() {
        let s = Scratch::new("in-use");
        let model = s.mesh("tetra.obj", 0.0);
        let written = cache_model(&s.cache(), &model);
        let used = files_in_use(&s.cache(), &model, &[TableParams::default()]).unwrap();
        assert_eq!(used, written);
        // With no stamp and no stored mesh the file is read and parsed: the same names.
        for f in &written[..2] {
            std::fs::remove_file(f).unwrap();
        }
        assert_eq!(files_in_use(&s.cache(), &model, &[TableParams::default()]).unwrap(), written);
        assert!(!written[0].exists() && !written[1].exists(), "finding them writes nothing");
        // The method's parameters name another table; a closed form has no cache files.
        let both = files_in_use(&s.cache(), &model, &[TableParams::default(), TableParams::method()]).unwrap();
        assert_eq!(both.len(), 4);
        assert_ne!(both[2], both[3]);
        let toml = s.0.join("meshes").join("ball.toml");
        assert!(files_in_use(&s.cache(), &toml, &[TableParams::default()]).unwrap().is_empty());
        // A mesh file that does not parse is an error naming it.
        let bad = s.0.join("meshes").join("bad.obj");
        std::fs::write(&bad, "v 0 0\nf 1 2 3\n").unwrap();
        let e = files_in_use(&s.cache(), &bad, &[TableParams::default()]).unwrap_err().to_string();
        assert!(e.contains("bad.obj"), "{e}");
    }

    #[test]
    fn a_prune_removes_what_no_load_reads_again_and_nothing_else() {
        let s = Scratch::new("unused");
        let cache = s.cache();
        let kept = cache_model(&cache, &s.mesh("kept.obj", 0.0));
        let gone_model = s.mesh("gone.obj", 1.0);
        let gone = cache_model(&cache, &gone_model);
        std::fs::remove_file(&gone_model).unwrap();
        let changed_model = s.mesh("changed.obj", 2.0);
        let changed = cache_model(&cache, &changed_model);
        // An edit that changes the size: the identity differs however coarse the clock.
        let mut edited = std::fs::read_to_string(&changed_model).unwrap();
        edited.push_str("# edited\n");
        std::fs::write(&changed_model, edited).unwrap();
        // A damaged stamp, a table of a format no build reads now, one of a newer build, another
        // program's files, a table whose header is not ours.
        let damaged = cache.join("damaged-0123456789abcdef.stamp");
        let mut bytes = std::fs::read(&kept[0]).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&damaged, &bytes).unwrap();
        let hash = [7u8; 32];
        let old = cache.join("old-0123456789abcdef.table");
        std::fs::write(&old, encode_version(4, &hash, &LookupTable::new(Vec::new()), None).unwrap()).unwrap();
        let newer = cache.join("newer-0123456789abcdef.table");
        std::fs::write(&newer, encode_version(99, &hash, &LookupTable::new(Vec::new()), None).unwrap()).unwrap();
        let foreign = cache.join("notes.txt");
        std::fs::write(&foreign, "mine").unwrap();
        let not_ours = cache.join("x-0123456789abcdef.mesh");
        std::fs::write(&not_ours, [0xff; 40]).unwrap();
        // Temporary files of unfinished writes: one fresh, one two hours old.
        let fresh_tmp = cache.join(".kept-0123456789abcdef.table.12.0.5.tmp");
        let old_tmp = cache.join(".kept-0123456789abcdef.mesh.12.1.5.tmp");
        std::fs::write(&fresh_tmp, "partial").unwrap();
        std::fs::write(&old_tmp, "partial").unwrap();
        let now = SystemTime::now();
        let two_hours_ago = now - Duration::from_secs(7200);
        std::fs::File::options().write(true).open(&old_tmp).unwrap().set_modified(two_hours_ago).unwrap();

        let dry = prune_at(&cache, None, true, now).unwrap();
        let expected_removed = {
            let mut v = vec![gone[0].clone(), changed[0].clone(), damaged.clone(), old.clone(), old_tmp.clone()];
            v.sort();
            v
        };
        assert_eq!(dry.removed.iter().map(|f| f.path.clone()).collect::<Vec<_>>(), expected_removed, "{dry:#?}");
        assert!(expected_removed.iter().all(|p| p.exists()), "a dry run removes nothing");
        assert!(reason_of(&dry, &gone[0]).contains("is gone"), "{dry:#?}");
        assert!(reason_of(&dry, &changed[0]).contains("changed since"), "{dry:#?}");
        assert!(reason_of(&dry, &damaged).contains("damaged"), "{dry:#?}");
        assert!(reason_of(&dry, &old).contains("format 4"), "{dry:#?}");
        assert!(reason_of(&dry, &old_tmp).contains("did not finish"), "{dry:#?}");
        let mut alone = names(&dry.left_alone);
        alone.sort();
        assert_eq!(
            alone,
            [".kept-0123456789abcdef.table.12.0.5.tmp", "newer-0123456789abcdef.table", "notes.txt", "x-0123456789abcdef.mesh"]
        );
        // Kept: every stored mesh and table of a readable format (whether its model is still
        // around is not known without the databases) and the live stamp.
        assert_eq!(dry.kept, 7, "{dry:#?}");
        assert_eq!(dry.removed_bytes(), expected_removed.iter().map(|p| std::fs::metadata(p).unwrap().len()).sum::<u64>());

        let done = prune_at(&cache, None, false, now).unwrap();
        assert_eq!(done.removed, dry.removed);
        assert!(done.failed.is_empty());
        assert!(expected_removed.iter().all(|p| !p.exists()));
        for p in kept.iter().chain(&gone[1..]).chain(&changed[1..]).chain([&newer, &foreign, &not_ours, &fresh_tmp]) {
            assert!(p.exists(), "{} is kept", p.display());
        }
        // The kept model still loads from its stamp; a second prune finds nothing.
        assert!(matches!(file_key_in(&cache, &s.0.join("meshes/kept.obj"), true, 0), FileKey::Stamped(_)));
        assert!(prune_at(&cache, None, false, now).unwrap().removed.is_empty());
    }

    #[test]
    fn with_the_databases_in_use_every_other_file_goes() {
        let s = Scratch::new("keep");
        let cache = s.cache();
        let a = s.mesh("a.obj", 0.0);
        let b = s.mesh("b.obj", 1.0);
        let kept = cache_model(&cache, &a);
        let other = cache_model(&cache, &b);
        let newer = cache.join("newer-0123456789abcdef.mesh");
        std::fs::write(&newer, framed(MESH_MAGIC, 99, b"future")).unwrap();
        let keep: HashSet<OsString> = files_in_use(&cache, &a, &[TableParams::default(), TableParams::method()])
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_owned())
            .collect();
        let r = prune(&cache, Some(&keep), false).unwrap();
        let mut removed: Vec<PathBuf> = r.removed.iter().map(|f| f.path.clone()).collect();
        removed.sort();
        let mut expected = other.clone();
        expected.sort();
        assert_eq!(removed, expected, "{r:#?}");
        assert!(r.removed.iter().all(|f| f.reason == "not used by the kept databases"), "{r:#?}");
        assert_eq!(names(&r.left_alone), ["newer-0123456789abcdef.mesh"]);
        assert_eq!(r.kept, 3);
        assert!(kept.iter().all(|p| p.exists()) && other.iter().all(|p| !p.exists()));
        // A missing folder has nothing to prune.
        assert!(prune(&s.0.join("none"), None, false).unwrap().removed.is_empty());
    }

    #[test]
    fn only_cache_names_and_temporary_names_are_recognized() {
        assert_eq!(cache_kind("cow-0123456789abcdef.table"), Some("table"));
        assert_eq!(cache_kind("my-cow-0123456789abcdef.stamp"), Some("stamp"));
        assert_eq!(cache_kind("cow-0123456789ABCDEF.table"), None);
        assert_eq!(cache_kind("cow-0123456789abcde.mesh"), None);
        assert_eq!(cache_kind("cow.table"), None);
        assert_eq!(cache_kind("cow-0123456789abcdef.obj"), None);
        assert!(is_temporary(".cow-0123456789abcdef.table.41.0.123.tmp"));
        assert!(!is_temporary(".cow-0123456789abcdef.table.41.x.123.tmp"));
        assert!(!is_temporary(".notes.txt.41.0.123.tmp"));
        assert!(!is_temporary("cow-0123456789abcdef.table.41.0.123.tmp"));
    }
}
