//! The single writer's lock: an exclusive `flock` on `<database>.lock` and on the database file
//! itself, released when the [`super::Store`] is dropped (or the process dies).

use std::fs::{File, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::error::{Result, StoreError};

/// The lock file of the database at `path`: `<path>.lock`.
pub fn lock_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".lock");
    PathBuf::from(s)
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
    match file.try_lock() {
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
    match db.try_lock() {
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
