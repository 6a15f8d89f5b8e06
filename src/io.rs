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
    check_size(path, max_bytes, what)?;
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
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
/// The folder is created when missing.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Like [`write_atomic`], with the content streamed by `fill` into a buffered writer.
pub fn write_atomic_with(path: &Path, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let pending = PendingFile::new(path);
    let result = (|| {
        let file = std::fs::File::create(pending.temp_path())?;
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

#[cfg(test)]
mod tests {
    use super::*;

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
        let dir = std::env::temp_dir().join(format!("tactus-io-{}", std::process::id()));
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
