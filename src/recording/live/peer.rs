//! Who is on the other end of a loopback connection: the user owning its
//! socket, from the kernel's table of TCP sockets.

use std::net::{IpAddr, SocketAddr};

/// The user owning the socket that connected from `peer` to our `local`
/// address over loopback, from the kernel's table of TCP sockets (the
/// entry whose local end is the peer's and remote end ours).
pub(super) fn loopback_peer_uid(peer: SocketAddr, local: SocketAddr) -> Option<u32> {
    let table = if peer.is_ipv4() {
        "/proc/self/net/tcp"
    } else {
        "/proc/self/net/tcp6"
    };
    let text = std::fs::read_to_string(table).ok()?;
    socket_owner(&text, peer, local)
}

/// In a `/proc/net/tcp{,6}` table, the uid of the socket whose local
/// address is `local` and remote address `remote`.
pub(super) fn socket_owner(table: &str, local: SocketAddr, remote: SocketAddr) -> Option<u32> {
    table.lines().skip(1).find_map(|line| {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (l, r, uid) = (fields.get(1)?, fields.get(2)?, fields.get(7)?);
        (parse_addr(l)? == local && parse_addr(r)? == remote)
            .then(|| uid.parse().ok())
            .flatten()
    })
}

/// `0100007F:1F90` (IPv4: one little-endian word) or 32 hex digits (IPv6:
/// four such words), then the port in hex.
pub(super) fn parse_addr(text: &str) -> Option<SocketAddr> {
    let (ip, port) = text.split_once(':')?;
    let port = u16::from_str_radix(port, 16).ok()?;
    let word = |hex: &str| u32::from_str_radix(hex, 16).ok().map(u32::to_le_bytes);
    let ip: IpAddr = match ip.len() {
        8 => IpAddr::from(word(ip)?),
        32 => {
            let mut bytes = [0u8; 16];
            for (i, chunk) in bytes.chunks_mut(4).enumerate() {
                chunk.copy_from_slice(&word(ip.get(i * 8..i * 8 + 8)?)?);
            }
            IpAddr::from(bytes)
        }
        _ => return None,
    };
    Some(SocketAddr::new(ip, port))
}
