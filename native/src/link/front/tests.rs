use super::*;
use saner_shared::wire::messages::{Request, RequestBody};
use saner_shared::wire::remote_api::{ClientFrame, ClientMessage, ServerFrame, ServerMessage};

#[test]
fn request_heads_parse_and_odd_ones_are_refused() {
    let h = parse_head(b"GET /pkg/a.js?x=1 HTTP/1.1\r\nHost: h\r\nConnection: keep-alive, Upgrade")
        .expect("parses");
    assert_eq!(h.path, "/pkg/a.js");
    assert!(h.has_token("connection", "upgrade"));
    assert!(parse_head(b"GET /\r\n").is_err());
    assert!(parse_head(b"GET / SPDY/3").is_err());
    assert!(parse_head(b"GET / HTTP/1.1\r\nno colon").is_err());
    // More headers than any browser sends, and a value that is not text.
    let many: String = (0..=MAX_HEADERS).map(|k| format!("\r\nX-{k}: v")).collect();
    assert!(parse_head(format!("GET / HTTP/1.1{many}").as_bytes()).is_err());
    assert!(parse_head(b"GET / HTTP/1.1\r\nX: \xff\xfe").is_err());
    assert!(matches!(parse_head(b"\x00\x01"), Err(FrontError::Request(_))));
}

#[test]
fn a_refusal_carries_the_sequence_of_requests_that_asked() {
    let sequence = |frame: &[u8]| {
        ServerFrame::decode(&refusal(frame, "bad").expect("an answer"))
            .expect("decodes")
            .sequence
    };
    assert_eq!(sequence(&[0x90, 7, 0, 0, 0]), Some(7));
    assert_eq!(sequence(&[0x02, 1, 0, 0, 0]), None);
    assert_eq!(sequence(&[0x82, 1]), None);
    assert_eq!(sequence(&[]), None);
    let f =
        ServerFrame::decode(&refusal(&[0x82, 1, 0, 0, 0, 9], "why").expect("an answer")).expect("decodes");
    assert_eq!(
        f.message,
        ServerMessage::Error {
            message: "refused by the Saner agent: why".into()
        }
    );
}

#[test]
fn label_requests_are_signed_with_the_session_user() {
    use saner_shared::wire::remote_api::{Encoding, Qos};
    let request = Request {
        id: 4,
        body: RequestBody::Label {
            name: "demo-1".into(),
            task: Some("open-oven".into()),
            mark: vec![],
            unmark: vec![],
            verdict: None,
            by: Some("somebody else".into()),
        },
    };
    let frame = ClientFrame::new(ClientMessage::Put {
        key: "saner/r/request/label".into(),
        payload: request.encode(),
        encoding: Encoding::json(),
        attachment: None,
        timestamp: None,
        qos: Qos::default(),
    });
    let stamped = ClientFrame::decode(&stamp_label(frame, "ada").expect("stamped")).expect("decodes");
    let ClientMessage::Put { payload, .. } = stamped.message else {
        panic!("still a put");
    };
    match Request::decode(&payload).expect("a request").body {
        RequestBody::Label { by, task, .. } => {
            assert_eq!(by.as_deref(), Some("ada via page"));
            assert_eq!(task.as_deref(), Some("open-oven"));
        }
        other => panic!("{other:?}"),
    }
    let junk = ClientFrame::new(ClientMessage::Put {
        key: "saner/r/request/label".into(),
        payload: b"not json".to_vec(),
        encoding: Encoding::json(),
        attachment: None,
        timestamp: None,
        qos: Qos::default(),
    });
    assert!(stamp_label(junk, "ada").is_err());
}

#[test]
fn host_names_other_than_loopback_are_told_apart() {
    let host = |h: &str| Head {
        headers: vec![("Host".into(), h.into())],
        ..Head::default()
    };
    for ok in [
        "127.0.0.1:8080",
        "127.0.0.2",
        "localhost:80",
        "LOCALHOST",
        "[::1]:8080",
    ] {
        assert!(host(ok).host_is_loopback(), "{ok}");
    }
    for bad in [
        "evil.example:8080",
        "192.168.1.5:8080",
        "[fe80::1]:80",
        "",
        "127.0.0.1.evil.example",
    ] {
        assert!(!host(bad).host_is_loopback(), "{bad}");
    }
}

#[test]
fn one_address_holds_a_bounded_number_of_connections() {
    let open = ConnectionsByAddress::default();
    let a: IpAddr = "127.0.0.1".parse().expect("ip");
    let b: IpAddr = "127.0.0.2".parse().expect("ip");
    let mut held: Vec<AddressSlot> = (0..3).map(|_| open.take(a, 3).expect("under the cap")).collect();
    assert!(
        open.take(a, 3).is_none(),
        "a fourth from the same address is refused"
    );
    let other = open.take(b, 3).expect("another address has its own count");
    held.pop();
    let again = open.take(a, 3).expect("a closed connection frees its place");
    drop(held);
    drop(again);
    drop(other);
    assert_eq!(open.count(a), 0);
    assert!(
        open.open.lock().expect("lock").is_empty(),
        "addresses with nothing open are forgotten"
    );
}

#[test]
fn the_rate_limit_allows_a_burst_then_the_rate() {
    let mut rate = RateLimit::new(10);
    let burst = (0..100).filter(|_| rate.take()).count();
    assert_eq!(burst, 20, "twice the rate at once");
    std::thread::sleep(Duration::from_millis(250));
    let refilled = (0..100).filter(|_| rate.take()).count();
    assert!(
        (2..20).contains(&refilled),
        "{refilled} after a quarter second at 10/s"
    );
}

#[tokio::test]
async fn static_paths_cannot_leave_the_folder() {
    let dir = std::env::temp_dir().join(format!("saner-www-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("pkg")).expect("dir");
    std::fs::write(dir.join("index.html"), "<p>hi").expect("write");
    std::fs::write(dir.join("pkg/a.wasm"), [0, 97, 115, 109]).expect("write");
    assert_eq!(
        static_file(&dir, "/").await.expect("index").0,
        "text/html; charset=utf-8"
    );
    assert_eq!(
        static_file(&dir, "/pkg/a.wasm").await.expect("wasm").0,
        "application/wasm"
    );
    for bad in [
        "/../etc/passwd",
        "/pkg/../index.html",
        "/.git/config",
        "//index.html",
        "/index.html.bak",
        "/pkg/",
    ] {
        assert!(static_file(&dir, bad).await.is_err(), "{bad}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
