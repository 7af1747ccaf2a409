//! Output files that cannot destroy inputs (issue 19, item 1).
//!
//! Two rules for every file the program writes:
//! - an output never replaces an input: [`refuse_input`] compares the output's device and
//!   inode (after following symlinks) with every input's, so a hard link, a symlink or the
//!   same path spelled differently is caught before any work starts;
//! - an output appears only complete: [`AtomicFile`] writes to a hidden temporary file in the
//!   destination's directory and renames it into place on [`AtomicFile::commit`]; dropped
//!   without a commit (an error, a panic) it removes the temporary file, so a failed run
//!   leaves neither an empty nor a half-written file, and an existing file at the destination
//!   is kept until the new one is complete.

use crate::{Error, Result};
use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// `(device, inode)` of an existing file, following symlinks; `None` when it does not exist.
fn identity(path: &Path) -> Option<(u64, u64)> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
    }
    #[cfg(not(unix))]
    {
        std::fs::canonicalize(path).ok().map(|p| {
            use std::hash::{Hash, Hasher};
            let mut h = std::collections::hash_map::DefaultHasher::new();
            p.hash(&mut h);
            (0, h.finish())
        })
    }
}

/// Refuses `output` when it is the same file as any of `inputs` (same device and inode, so
/// also through a hard link or a symlink). An output that does not exist yet is always fine.
pub fn refuse_input<P: AsRef<Path>>(output: &Path, inputs: &[P]) -> Result<()> {
    let Some(out_id) = identity(output) else {
        return Ok(());
    };
    for input in inputs {
        let input = input.as_ref();
        if identity(input) == Some(out_id) {
            return Err(Error::OutputIsInput {
                output: output.display().to_string(),
                input: input.display().to_string(),
            });
        }
    }
    Ok(())
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A file written under a temporary name beside its destination and renamed into place when
/// complete. Implements `Write` and `Seek` (the MCAP writer seeks back to patch its header).
#[derive(Debug)]
pub struct AtomicFile {
    file: Option<File>,
    tmp: PathBuf,
    dest: PathBuf,
}

impl AtomicFile {
    /// Creates the temporary file for `dest` (in the same directory, so the rename cannot
    /// cross file systems).
    pub fn create(dest: impl AsRef<Path>) -> Result<Self> {
        let dest = dest.as_ref().to_path_buf();
        let dir = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or_else(|| Error::Io {
                file: dest.display().to_string(),
                action: "not a file name",
                source: std::io::Error::from(std::io::ErrorKind::InvalidInput),
            })?;
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!(".{name}.{}.{n}.partial", std::process::id()));
        let file = File::create(&tmp).map_err(|source| Error::Io {
            file: dest.display().to_string(),
            action: "cannot create file",
            source,
        })?;
        Ok(AtomicFile {
            file: Some(file),
            tmp,
            dest,
        })
    }

    /// The destination path.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// The temporary path the data are written to until [`commit`](Self::commit).
    pub fn temporary_path(&self) -> &Path {
        &self.tmp
    }

    fn file(&mut self) -> std::io::Result<&mut File> {
        self.file
            .as_mut()
            .ok_or_else(|| std::io::Error::other("file already committed"))
    }

    /// Flushes the data to the disk and renames the file into place.
    pub fn commit(mut self) -> Result<()> {
        let label = self.dest.display().to_string();
        if let Some(f) = self.file.take() {
            f.sync_all().map_err(|source| Error::Io {
                file: label.clone(),
                action: "cannot flush file to disk",
                source,
            })?;
        }
        std::fs::rename(&self.tmp, &self.dest).map_err(|source| Error::Io {
            file: label,
            action: "cannot move the finished file into place",
            source,
        })
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file()?.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file()?.flush()
    }
}

impl Seek for AtomicFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.file()?.seek(pos)
    }
}

/// Writes `bytes` to `dest` atomically (temporary file, then rename).
pub fn write_atomic(dest: impl AsRef<Path>, bytes: impl AsRef<[u8]>) -> Result<()> {
    let dest = dest.as_ref();
    let mut f = AtomicFile::create(dest)?;
    f.write_all(bytes.as_ref()).map_err(|source| Error::Io {
        file: dest.display().to_string(),
        action: "cannot write file",
        source,
    })?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("evdp-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("tmp dir");
        d
    }

    #[test]
    fn output_onto_input_is_refused_through_hard_and_symbolic_links() {
        let d = dir("refuse");
        let input = d.join("x.mcap");
        std::fs::write(&input, b"data").expect("write");
        let hard = d.join("hard.mcap");
        std::fs::hard_link(&input, &hard).expect("hard link");
        let sym = d.join("sym.mcap");
        #[cfg(unix)]
        std::os::unix::fs::symlink(&input, &sym).expect("symlink");
        let dotted = d.join(".").join("x.mcap");
        for out in [&input, &hard, &sym, &dotted] {
            let e = refuse_input(out, &[&input]).expect_err("same file must be refused");
            assert!(matches!(e, Error::OutputIsInput { .. }), "{e}");
        }
        assert!(refuse_input(&d.join("new.mcap"), &[&input]).is_ok());
        let other = d.join("other.mcap");
        std::fs::write(&other, b"data").expect("write");
        assert!(refuse_input(&other, &[&input]).is_ok());
        assert_eq!(std::fs::read(&input).expect("read"), b"data");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn atomic_file_keeps_the_old_file_until_commit_and_leaves_nothing_when_dropped() {
        let d = dir("atomic");
        let dest = d.join("f.toml");
        std::fs::write(&dest, b"old").expect("write");
        {
            let mut f = AtomicFile::create(&dest).expect("create");
            f.write_all(b"half").expect("write");
            assert_eq!(std::fs::read(&dest).expect("read"), b"old");
            // dropped without commit
        }
        assert_eq!(std::fs::read(&dest).expect("read"), b"old");
        let left: Vec<_> = std::fs::read_dir(&d).expect("ls").collect();
        assert_eq!(left.len(), 1, "temporary file left behind");
        write_atomic(&dest, b"new").expect("write_atomic");
        assert_eq!(std::fs::read(&dest).expect("read"), b"new");
        let fresh = d.join("fresh.json");
        {
            let _f = AtomicFile::create(&fresh).expect("create");
        }
        assert!(!fresh.exists(), "an uncommitted output must not appear");
        let _ = std::fs::remove_dir_all(&d);
    }
}
