//! Who is on the other end of the operator socket: the peer's user, its
//! primary group and its supplementary groups, as the kernel recorded them
//! when the peer connected.
//!
//! The primary group (`SO_PEERCRED`, through tokio) is not enough: an
//! operator added to the service's group with `usermod -aG` has it as a
//! supplementary group. Those come from `SO_PEERGROUPS` (Linux 4.13), the
//! one socket option std and tokio do not wrap, so this module holds one
//! of the crate's five `unsafe` blocks (the others: the AVX2 kernel's
//! call, `cpu_time`'s `clock_gettime`, `resources`' `malloc_trim` and
//! `mallopt`). Asking the user database instead
//! (getgrouplist) would say which groups the user *would* get at a new
//! login, not the ones the connecting process has.

use std::io;
use std::os::fd::{AsRawFd, BorrowedFd};

/// At most this many supplementary groups are read (the kernel's own limit
/// is 65536).
const MAX_GROUPS: usize = 65536;

/// The supplementary groups of the peer of the connected Unix socket `fd`.
///
/// # Errors
/// The socket option's error: `ENOPROTOOPT` on kernels before 4.13,
/// `ENODATA` on a socket without a peer.
pub fn peer_groups(fd: BorrowedFd<'_>) -> io::Result<Vec<libc::gid_t>> {
    let gid_len = std::mem::size_of::<libc::gid_t>();
    let mut groups: Vec<libc::gid_t> = vec![0; 32];
    loop {
        let mut len = libc::socklen_t::try_from(groups.len() * gid_len)
            .map_err(|_| io::Error::other("too many groups"))?;
        // SAFETY: `groups` is valid for writes of `len` bytes, gid_t-aligned,
        // and outlives the call; `fd` is a borrowed, open descriptor; the
        // kernel writes at most `len` bytes and stores the size it needs or
        // wrote in `len`.
        #[allow(unsafe_code)]
        let r = unsafe {
            libc::getsockopt(
                fd.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_PEERGROUPS,
                groups.as_mut_ptr().cast(),
                &mut len,
            )
        };
        let len = len as usize;
        if r == 0 {
            groups.truncate(len / gid_len);
            return Ok(groups);
        }
        let e = io::Error::last_os_error();
        let needed = len / gid_len;
        if e.raw_os_error() == Some(libc::ERANGE) && needed > groups.len() && needed <= MAX_GROUPS {
            groups.resize(needed, 0);
            continue;
        }
        return Err(e);
    }
}

#[cfg(test)]
mod tests {
    use std::os::fd::AsFd;
    use std::os::unix::net::UnixStream;

    use super::*;

    /// A socket pair's peer is this process: its groups are ours.
    #[test]
    fn the_peer_of_a_socket_pair_has_our_groups() {
        let (a, _b) = UnixStream::pair().unwrap();
        let mut ours: Vec<u32> = std::fs::read_to_string("/proc/self/status")
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix("Groups:"))
            .unwrap()
            .split_whitespace()
            .map(|g| g.parse().unwrap())
            .collect();
        let mut theirs = peer_groups(a.as_fd()).unwrap();
        ours.sort_unstable();
        theirs.sort_unstable();
        assert_eq!(theirs, ours);
    }
}
