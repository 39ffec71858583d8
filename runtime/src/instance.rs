//! One daemon per robot's files: before a run opens anything it writes (the telemetry log, the
//! control socket), it takes an exclusive `flock` on `<file>.lock` beside each. A second
//! instance configured with the same log or socket is refused there, having truncated,
//! unlinked or bound nothing of the first's. The kernel drops the lock with the process, so a
//! crashed daemon leaves no stale lock behind (the lock file itself stays, empty).

use std::fs::{File, OpenOptions};
use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// Why the locks could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum InstanceError {
    /// Another process holds the lock.
    #[error(
        "{}: another dribble-rt instance is using {} (its lock is held); this one changed nothing",
        lock.display(),
        resource.display()
    )]
    Held {
        /// The lock file.
        lock: PathBuf,
        /// The file it guards.
        resource: PathBuf,
    },
    /// The lock file could not be opened or locked.
    #[error("{}: {source}", lock.display())]
    Io {
        /// The lock file.
        lock: PathBuf,
        /// The OS error.
        source: io::Error,
    },
}

/// The held locks; dropping it releases them.
#[derive(Debug)]
pub struct InstanceLock {
    _files: Vec<File>,
}

/// The lock file guarding `resource`.
pub fn lock_path(resource: &Path) -> PathBuf {
    let mut name = resource.as_os_str().to_owned();
    name.push(".lock");
    PathBuf::from(name)
}

impl InstanceLock {
    /// Lock every resource in `resources` (all or none).
    pub fn acquire<'a>(
        resources: impl IntoIterator<Item = &'a Path>,
    ) -> Result<Self, InstanceError> {
        let files = resources
            .into_iter()
            .map(lock_one)
            .collect::<Result<_, _>>()?;
        Ok(Self { _files: files })
    }
}

fn lock_one(resource: &Path) -> Result<File, InstanceError> {
    let lock = lock_path(resource);
    let io_error = |source| InstanceError::Io {
        lock: lock.clone(),
        source,
    };
    // Opened without truncation: the file carries no data, only the lock.
    let file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .open(&lock)
        .map_err(io_error)?;
    // SAFETY: flock(2) on a descriptor this function owns; the result is checked.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc == 0 {
        return Ok(file);
    }
    let err = io::Error::last_os_error();
    if err.kind() == io::ErrorKind::WouldBlock {
        Err(InstanceError::Held {
            lock,
            resource: resource.to_path_buf(),
        })
    } else {
        Err(io_error(err))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let dir = std::env::temp_dir().join(format!("dribble-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("telemetry.log");
        std::fs::write(&log, b"first instance's records").unwrap();
        let first = InstanceLock::acquire([log.as_path()]).unwrap();
        let err = InstanceLock::acquire([log.as_path()]).unwrap_err();
        assert!(matches!(err, InstanceError::Held { .. }), "{err}");
        assert!(err.to_string().contains("telemetry.log.lock"), "{err}");
        assert_eq!(std::fs::read(&log).unwrap(), b"first instance's records");
        drop(first);
        InstanceLock::acquire([log.as_path()]).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
