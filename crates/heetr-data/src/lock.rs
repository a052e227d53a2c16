//! One writer per dataset directory: an exclusive advisory lock on `DIR/.heetr.lock`.
//!
//! Every command that writes episodes into a dataset directory (`heetr collect`, every
//! `heetr import`, `heetr data index`) holds a [`DatasetLock`] on it from before it looks at the
//! files already there until it is done (the manifest included). A second writer does not wait:
//! [`DatasetLock::acquire`] fails at once with [`DataError::Locked`], which names the holder
//! (pid, host, command line, start time) that the lock file records.
//!
//! The lock is the OS's (`flock(2)` through [`std::fs::File::try_lock`]), not the file's
//! existence: it is released when the holder exits however it exits (`kill -9` included), so a
//! lock file left behind never blocks anyone. The dataset commands never remove the file (removing
//! it would let two processes lock two different files of the same name); a caller that does
//! remove its lock file (`heetr export lerobot`'s own lock directory) checks
//! [`DatasetLock::is_current`] after acquiring and acquires again when it is not. Readers (`heetr pretrain`,
//! `heetr data info`) take no lock: episodes appear by an atomic rename and a manifest written
//! while a writer runs is stale (rebuilt) once the writer adds a file.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// The lock file's name inside a dataset directory.
pub const LOCK_FILE: &str = ".heetr.lock";

/// Who holds a dataset directory: what the lock file records (JSON).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LockHolder {
    pub pid: u32,
    pub host: String,
    /// The holder's command line, arguments joined by spaces.
    pub command: String,
    /// When it took the lock, seconds since the Unix epoch.
    pub since_unix: u64,
}

impl LockHolder {
    fn this_process() -> Self {
        LockHolder {
            pid: std::process::id(),
            host: hostname(),
            command: std::env::args().collect::<Vec<_>>().join(" "),
            since_unix: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
        }
    }
}

impl std::fmt::Display for LockHolder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "pid {} on {} (`{}`), since {}",
            self.pid,
            self.host,
            self.command,
            utc(self.since_unix)
        )
    }
}

/// An exclusive hold on one dataset directory, released when dropped (or when the process ends).
#[derive(Debug)]
pub struct DatasetLock {
    dir: PathBuf,
    file: File,
}

impl DatasetLock {
    /// Creates `dir` if needed and locks `dir/.heetr.lock`, recording this process as the holder.
    /// Fails at once with [`DataError::Locked`] (naming the holder) when another process, or
    /// another `DatasetLock` of this one, holds it; with [`DataError::Io`] when the directory or
    /// the file cannot be created.
    pub fn acquire(dir: impl AsRef<Path>) -> Result<DatasetLock> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| DataError::io(&path, e))?;
        lock_or_name_holder(&mut file, &dir, &path)?;
        // Who holds it is for the message of the next writer; the lock itself is what counts, so
        // a record that cannot be written (a full disk) does not stop this one.
        let text = serde_json::to_string(&LockHolder::this_process()).expect("holder serializes");
        let record = file
            .set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| file.write_all(text.as_bytes()))
            .and_then(|()| file.flush());
        if let Err(e) = record {
            tracing::warn!("{}: cannot record the lock's holder: {e}", path.display());
        }
        Ok(DatasetLock { dir, file })
    }

    /// The locked directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Whether `dir/.heetr.lock` is still the file this lock holds: false once it was removed
    /// (or replaced) after this process opened it, when the lock guards nothing. Only a caller
    /// that removes lock files needs to ask (after acquiring; then acquire again).
    pub fn is_current(&self) -> bool {
        let now = std::fs::metadata(self.dir.join(LOCK_FILE));
        #[cfg(unix)]
        {
            use std::os::unix::fs::MetadataExt;
            match (self.file.metadata(), now) {
                (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
                _ => false,
            }
        }
        #[cfg(not(unix))]
        {
            now.is_ok()
        }
    }

    /// Who holds `dir` now, if anyone: `None` when it is free (nothing is locked by asking).
    pub fn holder(dir: impl AsRef<Path>) -> Result<Option<String>> {
        let path = dir.as_ref().join(LOCK_FILE);
        let mut file = match File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(DataError::io(&path, e)),
        };
        match file.try_lock_shared() {
            Ok(()) => Ok(None),
            Err(TryLockError::WouldBlock) => Ok(Some(
                (0..20)
                    .find_map(|i| {
                        if i > 0 {
                            std::thread::sleep(Duration::from_millis(25));
                        }
                        read_holder(&mut file)
                    })
                    .unwrap_or_else(|| "a process that recorded nothing about itself".into()),
            )),
            Err(TryLockError::Error(e)) => Err(DataError::io(&path, e)),
        }
    }
}

impl Drop for DatasetLock {
    fn drop(&mut self) {
        // Clear the record before the OS releases the lock with the file.
        let _ = self.file.set_len(0);
    }
}

/// Takes the lock, or says who holds it. An empty record is a moment, not a holder: one that
/// has just locked and not yet written, or one that has just released (cleared the record) while
/// a child it forked has not yet exec'd and still shares the locked file; so an empty record
/// means try again for a while, and only a record, or a lock held that long, is refused.
fn lock_or_name_holder(file: &mut File, dir: &Path, path: &Path) -> Result<()> {
    for _ in 0..40 {
        match file.try_lock() {
            Ok(()) => return Ok(()),
            Err(TryLockError::WouldBlock) => {
                if let Some(holder) = read_holder(file) {
                    return Err(DataError::Locked {
                        dir: dir.to_path_buf(),
                        holder,
                    });
                }
            }
            Err(TryLockError::Error(e)) => return Err(DataError::io(path, e)),
        }
        std::thread::sleep(Duration::from_millis(25));
    }
    Err(DataError::Locked {
        dir: dir.to_path_buf(),
        holder: "a process that recorded nothing about itself".into(),
    })
}

/// The holder as the lock file records it, None while the record is empty.
fn read_holder(file: &mut File) -> Option<String> {
    let mut text = String::new();
    file.seek(SeekFrom::Start(0))
        .and_then(|_| file.read_to_string(&mut text))
        .ok()?;
    let text = text.trim();
    (!text.is_empty()).then(|| match serde_json::from_str::<LockHolder>(text) {
        Ok(h) => h.to_string(),
        Err(_) => format!("a process that recorded `{text}`"),
    })
}

fn hostname() -> String {
    ["/proc/sys/kernel/hostname", "/etc/hostname"]
        .iter()
        .find_map(|p| {
            std::fs::read_to_string(p)
                .ok()
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
        })
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown host".into())
}

/// `2026-12-18 09:40:01 UTC` for seconds since the Unix epoch.
fn utc(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates() {
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc(951_782_400), "2000-02-29 00:00:00 UTC");
        assert_eq!(utc(1_797_586_801), "2026-12-18 09:40:01 UTC");
    }

    #[test]
    fn a_second_lock_fails_and_names_the_holder_until_the_first_is_dropped() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("ds");
        let first = DatasetLock::acquire(&dir).unwrap();
        assert!(dir.join(LOCK_FILE).is_file());
        let err = DatasetLock::acquire(&dir).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, DataError::Locked { .. }), "{msg}");
        assert!(
            msg.contains(&format!("pid {}", std::process::id())) && msg.contains(" UTC"),
            "{msg}"
        );
        assert!(DatasetLock::holder(&dir).unwrap().is_some());
        drop(first);
        assert_eq!(DatasetLock::holder(&dir).unwrap(), None);
        // the file stays; it does not block
        assert!(dir.join(LOCK_FILE).is_file());
        let again = DatasetLock::acquire(&dir).unwrap();
        assert_eq!(again.dir(), dir);
    }

    /// A lock held with an empty record (a holder between locking and writing, or a released one
    /// still shared by a child between fork and exec) is waited for, not refused at once.
    #[test]
    fn an_empty_record_is_a_moment_not_a_holder() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("ds");
        std::fs::create_dir_all(&dir).unwrap();
        let other = File::create(dir.join(LOCK_FILE)).unwrap();
        other.try_lock().unwrap();
        let release = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(200));
            drop(other);
        });
        let lock = DatasetLock::acquire(&dir).expect("acquired once the empty holder let go");
        release.join().unwrap();
        drop(lock);
        let other = File::create(dir.join(LOCK_FILE)).unwrap();
        other.try_lock().unwrap();
        let msg = DatasetLock::acquire(&dir).unwrap_err().to_string();
        assert!(msg.contains("recorded nothing about itself"), "{msg}");
    }

    #[test]
    fn a_lock_whose_file_was_removed_is_not_current() {
        let tmp = tempfile::tempdir().unwrap();
        let lock = DatasetLock::acquire(tmp.path()).unwrap();
        assert!(lock.is_current());
        std::fs::remove_file(tmp.path().join(LOCK_FILE)).unwrap();
        assert!(!lock.is_current());
        // a new file of the same name is another lock: this one still guards nothing
        let other = DatasetLock::acquire(tmp.path()).unwrap();
        assert!(other.is_current() && !lock.is_current());
    }

    #[test]
    fn a_lock_file_left_by_a_dead_process_does_not_block() {
        let tmp = tempfile::tempdir().unwrap();
        let holder = LockHolder {
            pid: 999_999,
            host: "elsewhere".into(),
            command: "heetr collect metaworld".into(),
            since_unix: 1,
        };
        std::fs::write(
            tmp.path().join(LOCK_FILE),
            serde_json::to_string(&holder).unwrap(),
        )
        .unwrap();
        let lock = DatasetLock::acquire(tmp.path()).unwrap();
        let text = std::fs::read_to_string(tmp.path().join(LOCK_FILE)).unwrap();
        let now: LockHolder = serde_json::from_str(&text).unwrap();
        assert_eq!(now.pid, std::process::id());
        drop(lock);
    }
}
