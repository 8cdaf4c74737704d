//! The single writer's lock: an exclusive `flock` on `<database>.lock` and on the database file
//! itself, released when the [`super::Store`] is dropped (or the process dies).

use std::fs::{File, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::error::{Result, StoreError};

/// The lock file of the database at `path`: `<path>.lock`.
pub fn lock_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".lock");
    PathBuf::from(s)
}

/// How long a lock held elsewhere is retried before the store is reported locked.
const RETRY: Duration = Duration::from_millis(250);

/// `file.try_lock()`, retried for [`RETRY`] while it would block: a child process being
/// spawned by another thread of this process holds a copy of every open file description
/// (with its `flock`) from its fork until its exec closes them, so a writer that just closed
/// the store can find its own lock still held for that moment.
fn try_lock_briefly(file: &File) -> std::result::Result<(), TryLockError> {
    let until = Instant::now() + RETRY;
    loop {
        match file.try_lock() {
            Err(TryLockError::WouldBlock) if Instant::now() < until => std::thread::sleep(Duration::from_millis(5)),
            other => return other,
        }
    }
}

/// Takes the exclusive writer lock of the database at `path` (without waiting) and writes this
/// process's id into the lock file (for the error message of the next writer).
pub(super) fn lock_writer(path: &Path) -> Result<(File, File)> {
    let lock = lock_path(path);
    let io = |op| {
        let (path, lock) = (path.to_path_buf(), lock.clone());
        move |source| StoreError::Lock { path, lock, op, source }
    };
    let mut file =
        File::options().read(true).write(true).create(true).truncate(false).open(&lock).map_err(io("open"))?;
    match try_lock_briefly(&file) {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut text = String::new();
            let holder = match file.read_to_string(&mut text) {
                Ok(_) => match text.trim().strip_prefix("pid ").and_then(|p| p.parse::<u32>().ok()) {
                    Some(pid) => format!(", held by pid {pid}"),
                    None => String::new(),
                },
                Err(_) => String::new(),
            };
            return Err(StoreError::Locked { path: path.to_path_buf(), lock, holder });
        }
        Err(TryLockError::Error(e)) => return Err(io("lock")(e)),
    }
    // The database file itself is locked too: a lock file deleted (or replaced) while its
    // writer runs would otherwise let a second writer in. (`flock` and SQLite's own `fcntl`
    // byte-range locks are independent on local file systems.)
    let db = File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(io("open the database"))?;
    match try_lock_briefly(&db) {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let holder = ", by a writer whose lock file was deleted or replaced".to_owned();
            return Err(StoreError::Locked { path: path.to_path_buf(), lock, holder });
        }
        Err(TryLockError::Error(e)) => return Err(io("lock the database")(e)),
    }
    file.set_len(0).map_err(io("truncate"))?;
    file.seek(SeekFrom::Start(0)).map_err(io("seek"))?;
    file.write_all(format!("pid {}\n", std::process::id()).as_bytes()).map_err(io("write"))?;
    Ok((file, db))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A copy of the closed writer's descriptions (what a child being spawned holds until its
    /// exec) released a moment later: the next writer gets the lock; one kept is still refused.
    #[test]
    fn a_lock_held_for_a_moment_by_a_copy_is_taken_and_one_kept_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("campaign.sqlite");
        let (file, db) = lock_writer(&path).unwrap();
        let copies = (file.try_clone().unwrap(), db.try_clone().unwrap());
        drop((file, db));
        let release = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            drop(copies);
        });
        let again = lock_writer(&path).expect("the lock, once the copy is gone");
        release.join().unwrap();
        let kept = (again.0.try_clone().unwrap(), again.1.try_clone().unwrap());
        drop(again);
        assert!(matches!(lock_writer(&path), Err(StoreError::Locked { .. })));
        drop(kept);
    }
}
