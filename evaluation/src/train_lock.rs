//! The training lock of a memory file: one trainer at a time.

use crate::train::TrainError;
use std::path::{Path, PathBuf};

/// The lock file of a memory file under training.
pub fn lock_path(memory: &Path) -> PathBuf {
    let mut name = memory.file_name().unwrap_or_default().to_os_string();
    name.push(".train.lock");
    memory.with_file_name(name)
}

/// Holds the memory's training lock until dropped. Two trainers on one file would both run
/// the next episode and write its records twice; the operating system releases the lock when
/// the holder exits, however it exits.
#[derive(Debug)]
pub struct TrainLock {
    _file: std::fs::File,
}

impl TrainLock {
    pub fn acquire(memory: &Path) -> Result<Self, TrainError> {
        let lock = lock_path(memory);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock)
            .map_err(|e| TrainError::Lock {
                path: lock.clone(),
                detail: e.to_string(),
            })?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file }),
            Err(std::fs::TryLockError::WouldBlock) => Err(TrainError::Busy {
                path: memory.to_path_buf(),
                lock,
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(TrainError::Lock {
                path: lock,
                detail: e.to_string(),
            }),
        }
    }
}
