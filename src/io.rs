//! Small file helpers shared by every reader and writer: nothing is ever left half-written, and
//! no file is read whole before its size is checked against the limit for its kind.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Largest touch file (`tactus.touch.v1` JSON) read, bytes: 3 curves of
/// [`MAX_POINTS_PER_CURVE`](crate::touch::format::MAX_POINTS_PER_CURVE) points fit in a tenth of it.
pub const MAX_TOUCH_FILE_BYTES: u64 = 16 << 20;
/// Largest CSV curve file read, bytes.
pub const MAX_CSV_FILE_BYTES: u64 = 16 << 20;
/// Largest truth file read, bytes.
pub const MAX_TRUTH_FILE_BYTES: u64 = 1 << 20;
/// Largest closed-form model file (TOML) read, bytes.
pub const MAX_MODEL_FILE_BYTES: u64 = 1 << 20;
/// Largest session file read, bytes.
pub const MAX_SESSION_FILE_BYTES: u64 = 64 << 20;
/// Largest mesh file read, bytes.
pub const MAX_MESH_FILE_BYTES: u64 = 256 << 20;
/// Largest table-cache file read, bytes.
pub const MAX_CACHE_FILE_BYTES: u64 = 1 << 30;

/// A size in the unit a person reads best.
pub fn human_bytes(n: u64) -> String {
    if n >= 1 << 20 {
        format!("{:.1} MiB", n as f64 / (1u64 << 20) as f64)
    } else if n >= 1 << 10 {
        format!("{:.1} KiB", n as f64 / 1024.0)
    } else {
        format!("{n} bytes")
    }
}

fn too_large(size: u64, max_bytes: u64, what: &str) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidData,
        format!("the file is {}, more than the {} a {what} may be; refused before reading it", human_bytes(size), human_bytes(max_bytes)),
    )
}

/// Fails with a message naming the limit when the file at `path` is larger than `max_bytes`
/// (`what` names the kind of file, e.g. "touch file"), without reading it.
pub fn check_size(path: &Path, max_bytes: u64, what: &str) -> std::io::Result<()> {
    let size = std::fs::metadata(path)?.len();
    if size > max_bytes { Err(too_large(size, max_bytes, what)) } else { Ok(()) }
}

/// Reads a whole file of at most `max_bytes` (checked before reading, and again while reading
/// for files that grow or lie about their size, such as pipes).
pub fn read_capped(path: &Path, max_bytes: u64, what: &str) -> std::io::Result<Vec<u8>> {
    let file = std::fs::File::open(path)?;
    let size = file.metadata()?.len();
    if size > max_bytes {
        return Err(too_large(size, max_bytes, what));
    }
    // The whole file in one allocation (a `Take` gives `read_to_end` no size, which would grow
    // the buffer by doubling, copying it each time); one byte more, so that reading the end
    // does not grow it either.
    let mut bytes = Vec::with_capacity(size as usize + 1);
    file.take(max_bytes + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large(bytes.len() as u64, max_bytes, what));
    }
    Ok(bytes)
}

/// [`read_capped`] as UTF-8 text.
pub fn read_text_capped(path: &Path, max_bytes: u64, what: &str) -> std::io::Result<String> {
    let bytes = read_capped(path, max_bytes, what)?;
    String::from_utf8(bytes).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (invalid byte at offset {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// A fresh temporary path beside `path` (same folder, so the final rename is atomic):
/// `.NAME.PID.N.NANOS.tmp`, unique within the process (a counter) and across processes (the pid).
pub fn temp_path_beside(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    dir.join(format!(".{name}.{}.{n}.{nanos}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` atomically: a uniquely named temporary file in the same folder,
/// synced, then renamed over the target, so a crash leaves either the old file or the new one.
/// The folder is created when missing. A symbolic link is written through (the file it names
/// is replaced, the link stays), and a target that is not a regular file (`/dev/null`, a
/// pipe) is written into as it is, not replaced by a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Refuses an output path that is one of the command's input files (the same file, through
/// any links), before any work: the write would replace the input.
pub fn refuse_overwriting_input(out: &Path, inputs: &[&Path]) -> anyhow::Result<()> {
    let Ok(target) = std::fs::canonicalize(out) else { return Ok(()) };
    for input in inputs {
        if std::fs::canonicalize(input).is_ok_and(|i| i == target) {
            anyhow::bail!("{}: the output is the input file {}; give another output path", out.display(), input.display());
        }
    }
    Ok(())
}

/// The most symbolic links [`write_atomic`] follows from one path to the file it writes.
const MAX_LINKS_FOLLOWED: usize = 40;

/// Where [`write_atomic`] writes for `path`: the path itself, or, through symbolic links, the
/// path they name (which may not exist yet).
fn write_target(path: &Path) -> std::io::Result<PathBuf> {
    let mut at = path.to_owned();
    for _ in 0..MAX_LINKS_FOLLOWED {
        match std::fs::symlink_metadata(&at) {
            Ok(m) if m.file_type().is_symlink() => {
                let to = std::fs::read_link(&at)?;
                at = if to.is_absolute() { to } else { at.parent().unwrap_or(Path::new("")).join(to) };
            }
            _ => return Ok(at),
        }
    }
    Err(std::io::Error::other(format!("more than {MAX_LINKS_FOLLOWED} symbolic links from here to a file (a loop?)")))
}

/// Like [`write_atomic`], with the content streamed by `fill` into a buffered writer.
pub fn write_atomic_with(path: &Path, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> std::io::Result<()> {
    let target = write_target(path)?;
    let path = target.as_path();
    if let Ok(m) = std::fs::metadata(path)
        && !m.is_file()
        && !m.is_dir()
    {
        // A device or a pipe: nothing to replace atomically, and replacing it would remove it.
        let mut w = std::io::BufWriter::new(std::fs::OpenOptions::new().write(true).open(path)?);
        fill(&mut w)?;
        return w.flush();
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| {
            // The bare error ("File exists") reads as if the output were there already.
            let in_the_way = dir.ancestors().find(|a| a.exists() && !a.is_dir());
            let why = match in_the_way {
                Some(f) => format!("{} is there and is not a folder", f.display()),
                None => e.to_string(),
            };
            std::io::Error::new(e.kind(), format!("cannot make the folder {} to write {} in: {why}", dir.display(), path.display()))
        })?;
    }
    let pending = PendingFile::new(path);
    let result = (|| {
        // Where the folder takes no new file (a read-only one, /proc), say which file failed:
        // the error alone reads as if the output were missing.
        let file = std::fs::File::create(pending.temp_path()).map_err(|e| {
            std::io::Error::new(
                e.kind(),
                format!("cannot create the temporary file {} to write through: {e}", pending.temp_path().display()),
            )
        })?;
        let mut w = std::io::BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()
    })();
    result?;
    pending.commit()
}

/// A file being written under a temporary name beside its target: [`PendingFile::commit`]
/// renames it over the target; dropped uncommitted, the temporary file is removed, so a failed
/// writer never leaves a half-written target (nor a stray temporary).
#[derive(Debug)]
pub struct PendingFile {
    temp: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl PendingFile {
    /// Reserves a temporary name beside `target` (nothing is created yet).
    pub fn new(target: &Path) -> PendingFile {
        PendingFile { temp: temp_path_beside(target), target: target.to_owned(), committed: false }
    }

    /// Where to write.
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// The file it becomes.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Renames the temporary file over the target.
    pub fn commit(mut self) -> std::io::Result<()> {
        std::fs::rename(&self.temp, &self.target)?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

/// Arrays of fixed-width numbers as one serde byte string, little-endian
/// (`#[serde(with = "crate::io::le_array")]`): postcard then writes a length and the bytes
/// instead of a varint per number, and reads them back at the speed of a copy (the table
/// cache's format 7). A byte string whose length is not a whole number of elements is refused.
pub mod le_array {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::{Deserializer, Serializer};

    /// A number stored in [`le_array`](self).
    pub trait Element: Copy {
        /// Its width, bytes.
        const WIDTH: usize;
        /// Appends its little-endian bytes.
        fn put(self, out: &mut Vec<u8>);
        /// Reads it from exactly [`Element::WIDTH`] bytes.
        fn get(bytes: &[u8]) -> Self;
    }

    macro_rules! element {
        ($($t:ty),*) => {$(
            impl Element for $t {
                const WIDTH: usize = std::mem::size_of::<$t>();
                fn put(self, out: &mut Vec<u8>) {
                    out.extend_from_slice(&self.to_le_bytes());
                }
                fn get(bytes: &[u8]) -> Self {
                    let mut b = [0u8; std::mem::size_of::<$t>()];
                    b.copy_from_slice(bytes);
                    <$t>::from_le_bytes(b)
                }
            }
        )*};
    }
    element!(u8, u16, u32, u64, f64);

    /// Serializes `values` as one byte string.
    pub fn serialize<T: Element, S: Serializer>(values: &[T], s: S) -> Result<S::Ok, S::Error> {
        let mut bytes = Vec::with_capacity(values.len() * T::WIDTH);
        for &v in values {
            v.put(&mut bytes);
        }
        s.serialize_bytes(&bytes)
    }

    /// Reads what [`serialize`] wrote (or, from a format without byte strings, a sequence of
    /// bytes).
    pub fn deserialize<'de, T: Element, D: Deserializer<'de>>(d: D) -> Result<Vec<T>, D::Error> {
        from_bytes(d, |bytes| {
            if !bytes.len().is_multiple_of(T::WIDTH) {
                return Err(format!("an array of {} bytes is not a whole number of {}-byte numbers", bytes.len(), T::WIDTH));
            }
            Ok(bytes.chunks_exact(T::WIDTH).map(T::get).collect())
        })
    }

    /// Reads one serde byte string and turns it into a value with `parse` (whose error becomes
    /// the format's).
    pub fn from_bytes<'de, T, D: Deserializer<'de>>(d: D, parse: impl FnOnce(&[u8]) -> Result<T, String>) -> Result<T, D::Error> {
        struct Bytes<F>(F);
        impl<'de, T, F: FnOnce(&[u8]) -> Result<T, String>> Visitor<'de> for Bytes<F> {
            type Value = T;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a byte string")
            }
            fn visit_bytes<E: Error>(self, bytes: &[u8]) -> Result<T, E> {
                (self.0)(bytes).map_err(E::custom)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<T, A::Error> {
                let mut bytes = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
                while let Some(b) = seq.next_element::<u8>()? {
                    bytes.push(b);
                }
                (self.0)(&bytes).map_err(A::Error::custom)
            }
        }
        d.deserialize_bytes(Bytes(parse))
    }
}

/// Numbers where ∞ is a value (no fit, a sum stopped at its bound), in JSON, which has no
/// infinity: a non-finite number is written as `null` (as serde_json writes it anyway) and
/// `null` is read back as ∞, so that a file holding one reads back instead of being refused.
/// For one `f64`; [`infinite_as_null_seq`] and [`infinite_as_null_pairs`] for sequences.
pub mod infinite_as_null {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// `x` as written: `None` (`null`) when not finite.
    pub(super) fn written(x: f64) -> Option<f64> {
        x.is_finite().then_some(x)
    }

    /// A number as read: ∞ for `null`.
    pub(super) fn read(x: Option<f64>) -> f64 {
        x.unwrap_or(f64::INFINITY)
    }

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        written(*v).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(read(Option::<f64>::deserialize(d)?))
    }
}

/// [`infinite_as_null`] for a sequence of numbers.
pub mod infinite_as_null_seq {
    use super::infinite_as_null::{read, written};
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|&x| written(x)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let v: Vec<Option<f64>> = Deserialize::deserialize(d)?;
        Ok(v.into_iter().map(read).collect())
    }
}

/// [`infinite_as_null`] for a sequence of pairs (a rotation profile's `(θ, ε)`): either number
/// may be ∞.
pub mod infinite_as_null_pairs {
    use super::infinite_as_null::{read, written};
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[(f64, f64)], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|&(a, b)| (written(a), written(b))))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<(f64, f64)>, D::Error> {
        let v: Vec<(Option<f64>, Option<f64>)> = Deserialize::deserialize(d)?;
        Ok(v.into_iter().map(|(a, b)| (read(a), read(b))).collect())
    }
}

/// A scratch folder for a test: `root/PID/name` in the temporary folder, created if missing (a
/// test that needs it empty removes what it holds). The first call of a process removes the
/// folders under `root` of earlier runs whose process is gone (where `/proc` tells), so that
/// the tests' files do not pile up. The unit tests use `tactus-unit` ([`test_scratch`]), the
/// integration tests `tactus-tests`.
#[doc(hidden)]
pub fn test_scratch_in(root: &str, name: &str) -> PathBuf {
    static CLEANED: std::sync::Once = std::sync::Once::new();
    let root = std::env::temp_dir().join(root);
    CLEANED.call_once(|| {
        let Ok(runs) = std::fs::read_dir(&root) else { return };
        if !Path::new("/proc/self").exists() {
            return;
        }
        for run in runs.flatten() {
            let pid = run.file_name().to_string_lossy().into_owned();
            let gone = pid.parse::<u32>().is_ok_and(|p| p != std::process::id() && !Path::new(&format!("/proc/{p}")).exists());
            if gone {
                let _ = std::fs::remove_dir_all(run.path());
            }
        }
    });
    let dir = root.join(std::process::id().to_string()).join(name);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

/// A unit test's scratch folder ([`test_scratch_in`] under `tactus-unit`).
#[cfg(test)]
pub(crate) fn test_scratch(name: &str) -> PathBuf {
    test_scratch_in("tactus-unit", name)
}

#[cfg(test)]
mod le_array_tests {
    use super::le_array;

    #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
    struct Arrays {
        #[serde(with = "le_array")]
        a: Vec<u16>,
        #[serde(with = "le_array")]
        b: Vec<u32>,
        #[serde(with = "le_array")]
        c: Vec<f64>,
    }

    /// Arrays read back bit for bit, in postcard (one byte string each: a length, then the
    /// bytes) and in JSON (a sequence of bytes); a byte string that is not a whole number of
    /// elements is refused.
    #[test]
    fn little_endian_arrays_read_back_and_a_partial_element_is_refused() {
        let v = Arrays { a: vec![0, 1, 0xffff], b: vec![7, u32::MAX], c: vec![-0.0, f64::NAN, 1e300] };
        let bytes = postcard::to_stdvec(&v).unwrap();
        assert_eq!(bytes.len(), 3 + 6 + 8 + 24, "a length byte and the raw numbers per array");
        let back: Arrays = postcard::from_bytes(&bytes).unwrap();
        assert_eq!((back.a.clone(), back.b.clone()), (v.a.clone(), v.b.clone()));
        assert_eq!(back.c.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), v.c.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
        let json: Arrays = serde_json::from_str(&serde_json::to_string(&v).unwrap().replace("NaN", "0")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(json.a, v.a);
        let mut odd = bytes.clone();
        odd[0] = 5;
        odd.remove(6);
        assert!(postcard::from_bytes::<Arrays>(&odd).is_err(), "a 5-byte array of u16 was read");
        let odd_json = r#"{"a":[1,2,3],"b":[],"c":[]}"#;
        let e = serde_json::from_str::<Arrays>(odd_json).unwrap_err().to_string();
        assert!(e.contains("an array of 3 bytes is not a whole number of 2-byte numbers"), "{e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An atomic write through a symbolic link replaces the file it names and keeps the link,
    /// a dangling link gets its file, a loop of links is an error, and a device is written
    /// into, not replaced by a regular file (as root, `--out /dev/null` replaced the device).
    #[cfg(unix)]
    #[test]
    fn an_atomic_write_goes_through_links_and_into_devices() {
        use std::os::unix::fs::{FileTypeExt, symlink};
        let dir = test_scratch("write-through-links");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let file = dir.join("sub/real.csv");
        std::fs::write(&file, "old").unwrap();
        let link = dir.join("link.csv");
        symlink("sub/real.csv", &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link stays a link");
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "new");
        let chained = dir.join("chained.csv");
        symlink(&link, &chained).unwrap();
        write_atomic(&chained, b"newer").unwrap();
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "newer");
        let dangling = dir.join("dangling.csv");
        symlink("sub/later.csv", &dangling).unwrap();
        write_atomic(&dangling, b"born").unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("sub/later.csv")).unwrap(), "born");
        let (a, b) = (dir.join("a"), dir.join("b"));
        symlink(&b, &a).unwrap();
        symlink(&a, &b).unwrap();
        let e = write_atomic(&a, b"x").unwrap_err().to_string();
        assert!(e.contains("symbolic links") && e.contains("loop"), "{e}");
        write_atomic(Path::new("/dev/null"), b"discarded").unwrap();
        assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device(), "/dev/null is still the device");
        let left: Vec<_> =
            std::fs::read_dir(&dir).unwrap().chain(std::fs::read_dir(dir.join("sub")).unwrap()).flatten().map(|e| e.file_name()).collect();
        assert!(left.iter().all(|n| !n.to_string_lossy().ends_with(".tmp")), "no temporary file left: {left:?}");
        // A file in a folder that takes no new file says which file could not be made (it
        // said only "No such file or directory").
        if Path::new("/proc/version").is_file() {
            let e = write_atomic(Path::new("/proc/version"), b"x").unwrap_err().to_string();
            assert!(e.starts_with("cannot create the temporary file /proc/.version."), "{e}");
        }
    }

    #[test]
    fn temporary_names_are_unique_and_beside_the_target() {
        let a = temp_path_beside(Path::new("/x/y/out.json"));
        let b = temp_path_beside(Path::new("/x/y/out.json"));
        assert_ne!(a, b);
        assert_eq!(a.parent(), Some(Path::new("/x/y")));
        assert!(a.file_name().unwrap().to_string_lossy().starts_with(".out.json."));
    }

    #[test]
    fn a_failed_writer_leaves_neither_target_nor_temporary() {
        let dir = test_scratch("io");
        let target = dir.join("t.txt");
        let err = write_atomic_with(&target, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "disk full");
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "no temporary left");
        write_atomic(&target, b"whole").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"whole");
        let big = dir.join("big.txt");
        std::fs::write(&big, vec![b'x'; 2048]).unwrap();
        let e = read_capped(&big, 1024, "test file").unwrap_err().to_string();
        assert!(e.contains("2.0 KiB") && e.contains("1.0 KiB a test file"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
