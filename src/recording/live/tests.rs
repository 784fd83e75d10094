use super::peer::{parse_addr, socket_owner};
use super::viewer::lock;
use super::*;

#[test]
fn only_loopback_or_an_allowed_host_may_serve() {
    let lan: IpAddr = "192.168.1.20".parse().unwrap();
    assert!(allowed("127.0.0.1".parse().unwrap(), &[]));
    assert!(allowed("::1".parse().unwrap(), &[]));
    assert!(!allowed(lan, &[]));
    assert!(!allowed("0.0.0.0".parse().unwrap(), &[lan]));
    assert!(allowed(lan, &[lan]));
}

#[test]
fn the_kernels_socket_table_names_the_peers_user() {
    let table = "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode\n\
        \x20  0: 0100007F:2227 00000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 1 1 0 100 0 0 10 0\n\
        \x20  1: 0100007F:A1B2 0100007F:2227 01 00000000:00000000 00:00000000 00000000 65534        0 2 1 0 20 4 30 10 -1\n";
    let server: SocketAddr = "127.0.0.1:8743".parse().unwrap();
    let client: SocketAddr = "127.0.0.1:41394".parse().unwrap();
    assert_eq!(socket_owner(table, client, server), Some(65534));
    assert_eq!(socket_owner(table, server, client), None);
    let v6 = parse_addr("00000000000000000000000001000000:1F90").unwrap();
    assert_eq!(v6, "[::1]:8080".parse().unwrap());
}

/// Our own loopback connection is found, owned by our user.
#[tokio::test]
async fn a_loopback_peer_is_found_in_the_table() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let server = listener.local_addr().unwrap();
    let _client = TcpStream::connect(server).await.unwrap();
    let (_accepted, peer) = listener.accept().await.unwrap();
    assert_eq!(
        loopback_peer_uid(peer, server),
        Some(rustix::process::getuid().as_raw())
    );
}

#[test]
fn a_slow_viewer_loses_the_oldest_and_they_are_counted() {
    let v = Viewer::new(1000);
    for n in 0..10u8 {
        v.push(1, u64::from(n), &[n; 300]);
    }
    // Three of 300 bytes fit in 1000: the seven oldest went.
    assert_eq!(v.dropped(), 7);
    let q = lock(&v.queue);
    assert_eq!(q.data.len(), 3);
    assert_eq!(q.data.front().map(|d| d.1), Some(7));
    assert!(q.data_bytes <= 1000);
}
