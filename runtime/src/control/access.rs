//! Who may use the control socket: the peer's credentials (`SO_PEERCRED`, `SO_PEERGROUPS`),
//! the access policy, and the directory checks that keep another user from replacing the
//! socket file.

use super::ControlError;
use std::ffi::CString;
use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};

/// Supplementary groups read from a peer at most (`NGROUPS_MAX` is 65536; a peer in more than
/// this many groups is checked on its first 1024 and its primary group).
const MAX_PEER_GROUPS: usize = 1024;

/// Who may use the control socket: the daemon's own uid, and members of `group` when set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PeerAccess {
    /// The daemon's effective uid.
    pub uid: u32,
    /// A group whose members may connect too (primary or supplementary membership).
    pub group: Option<u32>,
}

impl PeerAccess {
    /// This process's effective uid, no group.
    pub fn own_uid() -> Self {
        Self {
            // SAFETY: geteuid has no preconditions and cannot fail.
            uid: unsafe { libc::geteuid() },
            group: None,
        }
    }

    /// Whether `peer` may be served; the refusal names the peer and the rule.
    pub fn check(&self, peer: &PeerCredentials) -> Result<(), String> {
        if peer.uid == self.uid {
            return Ok(());
        }
        match self.group {
            Some(gid) if peer.gid == gid || peer.groups.contains(&gid) => Ok(()),
            Some(gid) => Err(format!(
                "peer uid {} (pid {}) may not use this control socket: only uid {} and members of group {gid} may",
                peer.uid, peer.pid, self.uid
            )),
            None => Err(format!(
                "peer uid {} (pid {}) may not use this control socket: only uid {} may",
                peer.uid, peer.pid, self.uid
            )),
        }
    }
}

impl Default for PeerAccess {
    fn default() -> Self {
        Self::own_uid()
    }
}

/// A connected peer as the kernel saw it at `connect` (or, for a server, at `listen`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PeerCredentials {
    /// Process id.
    pub pid: i32,
    /// Effective uid.
    pub uid: u32,
    /// Effective gid.
    pub gid: u32,
    /// Supplementary groups (empty when the kernel cannot say).
    pub groups: Vec<u32>,
}

/// The credentials of the process at the other end of `stream`.
pub fn peer_credentials(stream: &UnixStream) -> io::Result<PeerCredentials> {
    let fd = stream.as_raw_fd();
    let mut cred = libc::ucred {
        pid: 0,
        uid: 0,
        gid: 0,
    };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: `cred` is a valid ucred of `len` bytes for the kernel to fill.
    let rc = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&raw mut cred).cast(),
            &mut len,
        )
    };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    let mut groups = vec![0 as libc::gid_t; MAX_PEER_GROUPS];
    let mut len = (groups.len() * std::mem::size_of::<libc::gid_t>()) as libc::socklen_t;
    // SAFETY: `groups` has room for `len` bytes; the kernel writes at most that (ERANGE if
    // more are needed, then only the primary group is used).
    let rc = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_PEERGROUPS,
            groups.as_mut_ptr().cast(),
            &mut len,
        )
    };
    let count = if rc == 0 {
        len as usize / std::mem::size_of::<libc::gid_t>()
    } else {
        0
    };
    groups.truncate(count);
    Ok(PeerCredentials {
        pid: cred.pid,
        uid: cred.uid,
        gid: cred.gid,
        groups,
    })
}

/// The gid of group `name` (a name from the group database, or a number).
pub fn resolve_group(name: &str) -> Result<u32, ControlError> {
    let error = |reason: String| ControlError::Group {
        name: name.to_string(),
        reason,
    };
    if let Ok(gid) = name.parse::<u32>() {
        return Ok(gid);
    }
    let c_name = CString::new(name).map_err(|_| error("contains a NUL byte".into()))?;
    // SAFETY: group is plain old data; all-zero is a valid value for getgrnam_r to fill.
    let mut group: libc::group = unsafe { std::mem::zeroed() };
    let mut buf = vec![0 as libc::c_char; 16 * 1024];
    let mut found: *mut libc::group = std::ptr::null_mut();
    // SAFETY: every pointer is valid for the call; `buf` outlives the use of `group`.
    let rc = unsafe {
        libc::getgrnam_r(
            c_name.as_ptr(),
            &mut group,
            buf.as_mut_ptr(),
            buf.len(),
            &mut found,
        )
    };
    if rc != 0 {
        return Err(error(io::Error::from_raw_os_error(rc).to_string()));
    }
    if found.is_null() {
        return Err(error("no such group".into()));
    }
    Ok(group.gr_gid)
}

fn unsafe_directory(dir: &Path, reason: String) -> ControlError {
    ControlError::UnsafeDirectory {
        dir: dir.to_path_buf(),
        reason,
    }
}

/// Refuse a socket path whose directory another user could write: the directory itself must be
/// owned by `uid` or root and writable by its owner only; every directory above it must be owned
/// by `uid` or root and not writable by group or others unless sticky (like `/tmp`, where only
/// an entry's owner may rename or remove it).
pub fn check_socket_directory(path: &Path, uid: u32) -> Result<(), ControlError> {
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let dir = std::fs::canonicalize(parent).map_err(|source| ControlError::Io {
        path: parent.to_path_buf(),
        operation: "resolve the socket's directory",
        source,
    })?;
    let mut current: Option<PathBuf> = Some(dir.clone());
    while let Some(at) = current {
        let meta = std::fs::metadata(&at).map_err(|source| ControlError::Io {
            path: at.clone(),
            operation: "stat the socket's directory",
            source,
        })?;
        let mode = meta.permissions().mode() & 0o7777;
        let owner = meta.uid();
        if owner != uid && owner != 0 {
            return Err(unsafe_directory(
                &at,
                format!("owned by uid {owner}, neither this daemon's uid {uid} nor root"),
            ));
        }
        let writable_by_others = mode & 0o022 != 0;
        let sticky = mode & 0o1000 != 0;
        if at == dir && writable_by_others {
            return Err(unsafe_directory(
                &at,
                format!("mode {mode:04o} lets group or others write the socket's directory"),
            ));
        }
        if writable_by_others && !sticky {
            return Err(unsafe_directory(
                &at,
                format!(
                    "mode {mode:04o} lets group or others rename entries of a directory above the socket"
                ),
            ));
        }
        current = at.parent().map(Path::to_path_buf);
    }
    Ok(())
}

/// Connect to the daemon's control socket at `path` as a client, refusing a socket in a
/// directory others can write and a server that is neither this user nor root.
pub fn connect(path: &Path) -> Result<UnixStream, ControlError> {
    // SAFETY: geteuid has no preconditions and cannot fail.
    let own_uid = unsafe { libc::geteuid() };
    check_socket_directory(path, own_uid)?;
    let stream = UnixStream::connect(path).map_err(|source| ControlError::Io {
        path: path.to_path_buf(),
        operation: "connect to the control socket",
        source,
    })?;
    let server = peer_credentials(&stream).map_err(|source| ControlError::Io {
        path: path.to_path_buf(),
        operation: "read the server's credentials",
        source,
    })?;
    if server.uid != own_uid && server.uid != 0 {
        return Err(ControlError::Impostor {
            path: path.to_path_buf(),
            uid: server.uid,
            pid: server.pid,
            own_uid,
        });
    }
    Ok(stream)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peer(uid: u32, gid: u32, groups: &[u32]) -> PeerCredentials {
        PeerCredentials {
            pid: 42,
            uid,
            gid,
            groups: groups.to_vec(),
        }
    }

    #[test]
    fn the_own_uid_and_group_members_pass_and_others_are_named() {
        let only_uid = PeerAccess {
            uid: 1000,
            group: None,
        };
        assert_eq!(only_uid.check(&peer(1000, 1000, &[])), Ok(()));
        assert_eq!(
            only_uid.check(&peer(1001, 1000, &[1000])),
            Err("peer uid 1001 (pid 42) may not use this control socket: only uid 1000 may".into())
        );
        let with_group = PeerAccess {
            uid: 1000,
            group: Some(27),
        };
        assert_eq!(with_group.check(&peer(1001, 27, &[])), Ok(()));
        assert_eq!(with_group.check(&peer(1002, 1002, &[4, 27])), Ok(()));
        assert_eq!(
            with_group.check(&peer(0, 0, &[1, 2])),
            Err("peer uid 0 (pid 42) may not use this control socket: only uid 1000 and members of group 27 may".into())
        );
    }

    #[test]
    fn groups_resolve_by_name_or_number() {
        assert_eq!(resolve_group("root").unwrap(), 0);
        assert_eq!(resolve_group("4242").unwrap(), 4242);
        assert_eq!(
            resolve_group("no-such-group-here").unwrap_err().to_string(),
            "control group \"no-such-group-here\": no such group"
        );
    }
}
