//! What the workspace's tests share (a dev-dependency only): fresh scratch directories, free
//! loopback ports, allocation counting for the real-time paths, a first-order robot for the
//! protocol emulators, the mutation fuzzer of the parsers ([`fuzz`]) and the reference LCM
//! implementation reading the project's logs ([`reference_lcm`]).
//!
//! Counting needs the one counting allocator installed as the test binary's global allocator:
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOCATOR: dribble_test_support::CountingAllocator = dribble_test_support::CountingAllocator;
//! ```
//!
//! It is `dribble_onnx`'s, which the skills' own allocation accounting reads, so one allocator
//! serves the tests and the product.

mod first_order;
pub mod fuzz;
pub mod reference_lcm;

pub use first_order::FirstOrderRobot;

use std::ffi::OsStr;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

/// Heap bytes the whole process holds ([`live_heap_bytes`]) are counted by the same allocator:
/// a leak shows there and in nothing the system allocator reports.
pub use dribble_onnx::{CountingAllocator, live_heap_bytes};

/// A fresh, empty directory for one test, `<tmp>/dribble-<name>-<pid>`, owner-only (the
/// control socket refuses a directory others can write).
pub fn scratch(name: &str) -> Scratch {
    let dir = std::env::temp_dir().join(format!("dribble-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    Scratch(dir)
}

/// A test's scratch directory, removed when it drops unless the thread is panicking: a passing
/// test leaves nothing behind (every run used to leave ~100 MB of logs and recordings in the
/// temporary directory), a failing one leaves its files for a look.
#[derive(Debug)]
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<OsStr> for Scratch {
    fn as_ref(&self) -> &OsStr {
        self.0.as_os_str()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// `N` distinct UDP ports on 127.0.0.1 that were free a moment ago (all bound at once, so no
/// two are the same, then released).
pub fn free_loopback_ports<const N: usize>() -> [u16; N] {
    let sockets: [std::net::UdpSocket; N] = std::array::from_fn(|_| {
        std::net::UdpSocket::bind("127.0.0.1:0").expect("a UDP socket on 127.0.0.1")
    });
    sockets.map(|socket| {
        socket
            .local_addr()
            .expect("a bound socket's address")
            .port()
    })
}

/// Allocations and reallocations the calling thread made while running `f`.
///
/// # Panics
/// When [`CountingAllocator`] is not the global allocator (every count would read 0).
pub fn allocations_during<R>(f: impl FnOnce() -> R) -> (u64, R) {
    assert!(
        dribble_onnx::counting_active(),
        "install dribble_test_support::CountingAllocator as the global allocator"
    );
    let before = dribble_onnx::thread_allocations();
    let result = f();
    (dribble_onnx::thread_allocations() - before, result)
}

/// The stdout of a command that must have succeeded; its stderr is the failure message.
pub fn stdout_of_success(output: &std::process::Output) -> String {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static ALLOCATOR: CountingAllocator = CountingAllocator;

    #[test]
    fn the_counter_sees_an_allocation_and_its_bytes() {
        let (n, v) = allocations_during(|| vec![1u8; 4096]);
        assert_eq!((n, v.len()), (1, 4096));
        let (n, ()) = allocations_during(|| ());
        assert_eq!(n, 0);
    }

    #[test]
    fn scratch_directories_are_fresh_and_owner_only() {
        let dir = scratch("support-self-test");
        std::fs::write(dir.join("left"), b"x").unwrap();
        let again = scratch("support-self-test");
        assert_eq!(std::fs::read_dir(&again).unwrap().count(), 0);
        let mode = std::fs::metadata(&again).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o700);
        let path = again.to_path_buf();
        drop(again);
        assert!(!path.exists(), "a dropped scratch directory is removed");
    }
}
