//! HTTP/1.1 as the front reads and answers it: a bounded request head and body, and the
//! responses it sends.

use super::*;
use std::net::IpAddr;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

/// A parsed request head.
#[derive(Debug, Default)]
pub struct Head {
    pub method: String,
    pub path: String,
    pub(super) headers: Vec<(String, String)>,
}

impl Head {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    pub(super) fn has_token(&self, name: &str, token: &str) -> bool {
        self.header(name)
            .is_some_and(|v| v.split(',').any(|t| t.trim().eq_ignore_ascii_case(token)))
    }

    /// Whether a browser's `Origin`, if it sent one, is this agent (`Host`). Another site the
    /// supervisor has open must not act through the supervisor's browser.
    pub(super) fn same_origin(&self) -> bool {
        let Some(origin) = self.header("Origin") else {
            return true;
        };
        let host = self.header("Host").unwrap_or_default();
        let origin_host = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"))
            .unwrap_or_default();
        !origin_host.is_empty() && origin_host.eq_ignore_ascii_case(host)
    }

    /// Whether `Host` names loopback (`127.x.x.x`, `[::1]` or `localhost`, with a port).
    pub(super) fn host_is_loopback(&self) -> bool {
        let host = self.header("Host").unwrap_or_default();
        let name = if let Some(rest) = host.strip_prefix('[') {
            rest.split(']').next().unwrap_or_default()
        } else {
            host.rsplit_once(':').map_or(host, |(h, _)| h)
        };
        name.eq_ignore_ascii_case("localhost") || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
    }
}

/// Headers a request may carry; a browser sends about fifteen.
pub(super) const MAX_HEADERS: usize = 64;

/// A request head (without its blank line) as httparse reads it: HTTP/1.x only, every header
/// name and value UTF-8, at most [`MAX_HEADERS`] of them.
pub fn parse_head(bytes: &[u8]) -> Result<Head, FrontError> {
    let mut with_end = Vec::with_capacity(bytes.len() + 4);
    with_end.extend_from_slice(bytes);
    with_end.extend_from_slice(b"\r\n\r\n");
    parse_ended_head(&with_end)
}

/// [`parse_head`] of a head that still ends in its blank line, as it arrives.
fn parse_ended_head(with_end: &[u8]) -> Result<Head, FrontError> {
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut request = httparse::Request::new(&mut headers);
    match request.parse(with_end) {
        Ok(httparse::Status::Complete(_)) => {}
        Ok(httparse::Status::Partial) => {
            return Err(FrontError::Request("an incomplete request head".into()));
        }
        Err(e) => return Err(FrontError::Request(format!("{e}"))),
    }
    let (Some(method), Some(target)) = (request.method, request.path) else {
        return Err(FrontError::Request("no request line".into()));
    };
    let mut parsed = Vec::with_capacity(request.headers.len());
    for h in request.headers.iter() {
        let value = std::str::from_utf8(h.value)
            .map_err(|_| FrontError::Request(format!("header {} is not UTF-8", h.name)))?;
        parsed.push((h.name.to_owned(), value.trim().to_owned()));
    }
    Ok(Head {
        method: method.to_owned(),
        path: target.split('?').next().unwrap_or("/").to_owned(),
        headers: parsed,
    })
}

pub(super) async fn read_head<S: AsyncRead + Unpin>(stream: &mut S) -> Result<(Head, Vec<u8>), FrontError> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Err("closed before the request head ended".into());
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(end + 4);
            return Ok((parse_ended_head(&buf)?, rest));
        }
        if buf.len() > MAX_REQUEST_HEAD {
            return Err("request head over 16 KiB".into());
        }
    }
}

/// A request's body of `Content-Length` bytes, of which `rest` came with the head.
pub(super) async fn read_body<S: AsyncRead + Unpin>(
    stream: &mut S,
    head: &Head,
    mut rest: Vec<u8>,
) -> Result<Vec<u8>, FrontError> {
    let length: usize = head
        .header("Content-Length")
        .and_then(|l| l.parse().ok())
        .ok_or("a POST needs a Content-Length")?;
    if length > MAX_REQUEST_BODY {
        return Err(FrontError::Request(format!(
            "a body of {length} bytes: the limit is {MAX_REQUEST_BODY}"
        )));
    }
    let mut chunk = [0u8; 1024];
    while rest.len() < length {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Err("closed before the body ended".into());
        }
        rest.extend_from_slice(&chunk[..n]);
    }
    rest.truncate(length);
    Ok(rest)
}

/// One HTTP answer; the connection closes after it.
pub(super) struct Response<'a> {
    pub(super) status: &'a str,
    pub(super) content_type: &'a str,
    pub(super) body: &'a [u8],
    pub(super) headers: Vec<(&'static str, String)>,
}

impl<'a> Response<'a> {
    pub(super) fn new(status: &'a str, content_type: &'a str, body: &'a [u8]) -> Self {
        Self {
            status,
            content_type,
            body,
            headers: Vec::new(),
        }
    }

    pub(super) fn text(status: &'a str, body: &'a str) -> Self {
        Self::new(status, "text/plain; charset=utf-8", body.as_bytes())
    }

    pub(super) fn with(mut self, name: &'static str, value: String) -> Self {
        self.headers.push((name, value));
        self
    }

    pub(super) async fn send<S: AsyncWrite + Unpin>(self, stream: &mut S) -> std::io::Result<()> {
        // `same-origin`, not `no-referrer`: under no-referrer Chromium posts the login form
        // with `Origin: null`, which the origin check must refuse.
        let mut head = format!(
            "HTTP/1.1 {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\nX-Content-Type-Options: nosniff\r\nX-Frame-Options: DENY\r\nReferrer-Policy: same-origin\r\nConnection: close\r\n",
            self.status,
            self.content_type,
            self.body.len()
        );
        for (name, value) in &self.headers {
            head.push_str(&format!("{name}: {value}\r\n"));
        }
        head.push_str("\r\n");
        stream.write_all(head.as_bytes()).await?;
        stream.write_all(self.body).await?;
        stream.shutdown().await
    }
}

pub(super) fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}
