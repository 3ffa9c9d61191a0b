//! The simulated hosts the several-hosts tests run on (`secest_tests::netns`): three
//! namespaces on a bridge reach each other at their own addresses, and nothing is left
//! once they are dropped. (Nothing here connects to those addresses from the root
//! namespace: outside the namespaces they are not ours.)

use secest_tests::netns::{unavailable, Hosts};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::Duration;

#[test]
fn three_hosts_reach_each_other_and_are_removed() {
    if let Some(why) = unavailable() {
        eprintln!("skipped: {why}");
        return;
    }
    let hosts = Hosts::new(3).expect("namespaces");
    let names = hosts.names.clone();
    let addr: SocketAddr = format!("{}:7447", Hosts::addr_of(0)).parse().unwrap();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let server = hosts.run_in(0, move || {
        let l = TcpListener::bind(addr).expect("bind in host 0");
        ready_tx.send(()).unwrap();
        let (mut s, peer) = l.accept().expect("accept");
        let mut buf = [0u8; 5];
        s.read_exact(&mut buf).expect("read");
        s.write_all(b"pong!").expect("write");
        (peer.ip().to_string(), buf)
    });
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .expect("server up");
    let client = hosts.run_in(2, move || {
        let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).expect("connect");
        s.write_all(b"ping!").expect("write");
        let mut buf = [0u8; 5];
        s.read_exact(&mut buf).expect("read");
        buf
    });
    assert_eq!(&client.join().unwrap().unwrap(), b"pong!");
    let (peer, got) = server.join().unwrap().unwrap();
    assert_eq!(&got, b"ping!");
    assert_eq!(peer, Hosts::addr_of(2), "the client's address is host 2's");
    drop(hosts);
    for n in names {
        assert!(
            !std::path::Path::new("/run/netns").join(&n).exists(),
            "{n} was left behind"
        );
    }
}
