//! Servers that are not SUMO, or stop being one: every failure is a typed error naming the
//! command, never a hang or a panic (real TCP on 127.0.0.1).

use std::io::{Read, Write};
use std::net::TcpListener;
use std::time::Duration;
use traci::{Client, TraciError};

/// A loopback server that reads one message and answers `reply` (or closes at once).
fn server(reply: Option<Vec<u8>>) -> std::net::SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").expect("listener");
    let addr = listener.local_addr().expect("address");
    std::thread::spawn(move || {
        let Ok((mut stream, _)) = listener.accept() else {
            return;
        };
        let mut buf = [0u8; 256];
        let _ = stream.read(&mut buf);
        if let Some(bytes) = reply {
            let _ = stream.write_all(&bytes);
            // Keep the connection open so that a short answer is not read as a close.
            std::thread::sleep(Duration::from_secs(3));
        }
    });
    addr
}

fn connect(addr: std::net::SocketAddr) -> Client {
    Client::connect(addr, Duration::from_millis(500)).expect("connected")
}

#[test]
fn a_server_that_closes_is_told_apart_from_one_that_is_silent() {
    let closed = connect(server(None)).version();
    assert!(
        matches!(closed, Err(TraciError::Closed { ref command }) if command == "getVersion"),
        "{closed:?}"
    );
    // An HTTP server, say: it answers something that is not a TraCI length, then nothing.
    let silent = connect(server(Some(b"HT".to_vec()))).version();
    assert!(
        matches!(silent, Err(TraciError::Timeout { .. })),
        "{silent:?}"
    );
}

#[test]
fn a_wrong_server_is_a_protocol_error_not_an_allocation() {
    // "HTTP/1.1 ..." read as a length is 1.2 GB: refused, not allocated.
    let http = connect(server(Some(b"HTTP/1.1 400 Bad Request\r\n\r\n".to_vec()))).version();
    assert!(
        matches!(http, Err(TraciError::Protocol { ref detail, .. }) if detail.contains("bytes")),
        "{http:?}"
    );
    // A well-framed answer to another command.
    let mut other = vec![0, 0, 0, 11, 7, 0x02, 0, 0, 0, 0, 0];
    other[3] = other.len() as u8;
    let wrong = connect(server(Some(other))).version();
    assert!(
        matches!(wrong, Err(TraciError::Protocol { ref detail, .. }) if detail.contains("0x02")),
        "{wrong:?}"
    );
    // SUMO's own refusal carries its text.
    let mut refused = vec![0, 0, 0, 0, 11, 0x00, 0xFF, 0, 0, 0, 3, b'n', b'o', b'!'];
    refused[3] = refused.len() as u8;
    refused[4] = (refused.len() - 4) as u8;
    let no = connect(server(Some(refused))).version();
    assert!(
        matches!(no, Err(TraciError::Refused { ref description, .. }) if description == "no!"),
        "{no:?}"
    );
}

#[test]
fn nothing_listening_is_a_connect_error_naming_the_address() {
    let listener = TcpListener::bind("127.0.0.1:0").expect("listener");
    let addr = listener.local_addr().expect("address");
    drop(listener);
    match Client::connect(addr, Duration::from_millis(500)) {
        Err(e @ TraciError::Connect { .. }) => assert!(e.to_string().contains(&addr.to_string())),
        Err(other) => panic!("{other}"),
        Ok(_) => panic!("connected to a closed port"),
    }
}
