//! A small HTTP/1.1 server on a loopback address: `GET` only, one request per connection
//! (`Connection: close`), a thread per connection up to [`MAX_CONNECTIONS`], read and write timeouts, so a
//! stalled client costs one idle thread for at most [`IO_TIMEOUT`] and never touches the consumer.
//!
//! Requests whose `Host` is not a loopback name (`localhost`, `127.x.y.z`, `[::1]`) are refused (403): a web
//! page elsewhere that points a domain of its own at 127.0.0.1 (DNS rebinding) cannot read the state.
//! Every request must carry the viewer's access token ([`App::token`], random per start, printed only in the
//! URL): in the query (`?token=…`, which also sets an HttpOnly cookie for the page's own requests), in that
//! cookie, or as `Authorization: Bearer …`; else 403. Other local users can reach a loopback port, but not
//! without the token.

use std::io::{Read, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use crate::api::{App, history_json, state_json};

/// The page and its script and style, embedded.
const INDEX_HTML: &str = include_str!("../page/index.html");
const VIEW_JS: &str = include_str!("../page/view.js");
const VIEW_CSS: &str = include_str!("../page/view.css");

/// The answer to a request without the access token.
const FORBIDDEN_NO_TOKEN: &[u8] =
    b"forbidden: open the URL kinefuse view printed (its ?token=... is the page's access key)\n";

/// Connections served at once; more are answered 503 and closed.
pub const MAX_CONNECTIONS: usize = 32;
/// Longest wait for a request's head, and for a response to be taken by the client.
pub const IO_TIMEOUT: Duration = Duration::from_secs(2);
/// Largest request head read.
const MAX_HEAD: usize = 8 * 1024;

/// `addr` if it is a loopback address, else an error that says why only loopback is served.
pub fn check_loopback(addr: IpAddr) -> anyhow::Result<IpAddr> {
    if addr.is_loopback() {
        return Ok(addr);
    }
    anyhow::bail!(
        "refusing to listen on {addr}: kinefuse view serves loopback only (127.0.0.1 or ::1) and has no \
         authentication; to watch from another machine forward the port, e.g. ssh -L 8750:127.0.0.1:8750"
    )
}

/// Binds `addr:port` after [`check_loopback`].
pub fn bind(addr: IpAddr, port: u16) -> anyhow::Result<TcpListener> {
    let addr = check_loopback(addr)?;
    let at = SocketAddr::new(addr, port);
    TcpListener::bind(at).map_err(|e| {
        let hint = if e.kind() == std::io::ErrorKind::AddrInUse {
            " (another kinefuse view? pick another --port, or --port 0 for any free one)"
        } else {
            ""
        };
        anyhow::anyhow!("cannot listen on {at}: {e}{hint}")
    })
}

/// Accepts connections until `stop` is set (then one connection wakes it, see [`wake`]).
pub fn serve(listener: &TcpListener, app: &Arc<App>, stop: &AtomicBool) {
    let active = Arc::new(AtomicUsize::new(0));
    for conn in listener.incoming() {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        let Ok(stream) = conn else { continue };
        if active.load(Ordering::Relaxed) >= MAX_CONNECTIONS {
            let _ = stream.set_write_timeout(Some(Duration::from_millis(100)));
            let _ = respond(&stream, 503, "text/plain", b"busy\n");
            continue;
        }
        active.fetch_add(1, Ordering::Relaxed);
        let (app, count) = (Arc::clone(app), Arc::clone(&active));
        let spawned = std::thread::Builder::new().name("kinefuse-view-http".into()).spawn(move || {
            let _ = handle(&stream, &app);
            count.fetch_sub(1, Ordering::Relaxed);
        });
        if spawned.is_err() {
            active.fetch_sub(1, Ordering::Relaxed);
        }
    }
}

/// Unblocks [`serve`]'s accept after `stop` was set.
pub fn wake(addr: SocketAddr) {
    let _ = TcpStream::connect_timeout(&addr, Duration::from_millis(500));
}

/// A parsed request line and the headers the server looks at.
#[derive(Debug, PartialEq, Eq)]
pub struct Request {
    /// Method (`GET`).
    pub method: String,
    /// Path without the query.
    pub path: String,
    /// The query (after `?`), empty when none.
    pub query: String,
    /// The `Host` header.
    pub host: Option<String>,
    /// The `Cookie` header.
    pub cookie: Option<String>,
    /// The `Authorization` header.
    pub authorization: Option<String>,
}

/// Parses a request head (the bytes up to the blank line). `None` when it is not HTTP/1.x.
#[must_use]
pub fn parse_head(head: &str) -> Option<Request> {
    let mut lines = head.split("\r\n");
    let mut first = lines.next()?.split(' ');
    let (method, target, version) = (first.next()?, first.next()?, first.next()?);
    if !version.starts_with("HTTP/1.") || first.next().is_some() || !target.starts_with('/') {
        return None;
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let headers: Vec<(&str, &str)> = lines.filter_map(|l| l.split_once(':')).collect();
    let header = |name: &str| {
        headers.iter().find(|(k, _)| k.trim().eq_ignore_ascii_case(name)).map(|(_, v)| v.trim().to_string())
    };
    Some(Request {
        method: method.to_string(),
        path: path.to_string(),
        query: query.to_string(),
        host: header("host"),
        cookie: header("cookie"),
        authorization: header("authorization"),
    })
}

/// The cookie that carries the token for the page's own requests (one per port: browsers send a
/// 127.0.0.1 cookie to every port).
#[must_use]
pub fn token_cookie_name(port: u16) -> String {
    format!("kinefuse_view_{port}")
}

/// How a request proved it has the token; `None` when it did not.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// `?token=` in the query (the printed URL): the answer sets the cookie.
    Query,
    /// The cookie, or `Authorization: Bearer`.
    Held,
}

/// Whether `req` carries `token` (compared in constant time), and how.
#[must_use]
pub fn access(req: &Request, token: &str, port: u16) -> Option<Access> {
    if query_value(&req.query, "token").is_some_and(|t| same(t, token)) {
        return Some(Access::Query);
    }
    let name = token_cookie_name(port);
    let cookie = req.cookie.as_deref().is_some_and(|c| {
        c.split(';').filter_map(|kv| kv.trim().split_once('=')).any(|(k, v)| k == name && same(v, token))
    });
    let bearer =
        req.authorization.as_deref().and_then(|a| a.strip_prefix("Bearer ")).is_some_and(|t| same(t.trim(), token));
    (cookie || bearer).then_some(Access::Held)
}

/// Byte-wise equality whose time does not depend on where the first difference is.
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Whether a `Host` header names this machine's loopback (with or without a port).
#[must_use]
pub fn loopback_host(host: &str) -> bool {
    if let Ok(ip) = host.parse::<IpAddr>() {
        return ip.is_loopback();
    }
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split_once(']').map_or("", |(h, _)| h)
    } else {
        host.rsplit_once(':').map_or(host, |(h, _)| h)
    };
    name.eq_ignore_ascii_case("localhost") || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// The value of `key` in a query string (`a=1&b=2`).
#[must_use]
pub fn query_value<'a>(query: &'a str, key: &str) -> Option<&'a str> {
    query.split('&').filter_map(|kv| kv.split_once('=')).find(|(k, _)| *k == key).map(|(_, v)| v)
}

fn read_head(mut stream: &TcpStream) -> std::io::Result<Option<String>> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    while buf.len() < MAX_HEAD {
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            return Ok(None);
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            return Ok(Some(String::from_utf8_lossy(&buf[..end]).into_owned()));
        }
    }
    Ok(None)
}

fn handle(stream: &TcpStream, app: &App) -> std::io::Result<()> {
    stream.set_read_timeout(Some(IO_TIMEOUT))?;
    stream.set_write_timeout(Some(IO_TIMEOUT))?;
    let Some(head) = read_head(stream)? else {
        return respond(stream, 400, "text/plain", b"bad request\n");
    };
    let Some(req) = parse_head(&head) else {
        return respond(stream, 400, "text/plain", b"bad request\n");
    };
    if req.host.as_deref().is_some_and(|h| !loopback_host(h)) {
        return respond(stream, 403, "text/plain", b"forbidden: not a loopback host\n");
    }
    if req.method != "GET" {
        return respond(stream, 405, "text/plain", b"GET only\n");
    }
    let Some(how) = access(&req, &app.token, app.port) else {
        return respond(stream, 403, "text/plain", FORBIDDEN_NO_TOKEN);
    };
    if how == Access::Query && matches!(req.path.as_str(), "/" | "/index.html") {
        let cookie =
            format!("Set-Cookie: {}={}; Path=/; HttpOnly; SameSite=Strict\r\n", token_cookie_name(app.port), app.token);
        return respond_with(stream, 200, "text/html; charset=utf-8", INDEX_HTML.as_bytes(), &cookie);
    }
    let number = |k: &str| query_value(&req.query, k).and_then(|v| v.parse::<u64>().ok());
    match req.path.as_str() {
        "/" | "/index.html" => respond(stream, 200, "text/html; charset=utf-8", INDEX_HTML.as_bytes()),
        "/view.js" => respond(stream, 200, "text/javascript; charset=utf-8", VIEW_JS.as_bytes()),
        "/view.css" => respond(stream, 200, "text/css; charset=utf-8", VIEW_CSS.as_bytes()),
        "/model" => respond(stream, 200, "application/json", &app.model_json),
        "/state" => respond(stream, 200, "application/json", &state_json(app)),
        "/history" => respond(stream, 200, "application/json", &history_json(app, number("run"), number("since"))),
        _ => respond(stream, 404, "text/plain", b"not found\n"),
    }
}

fn respond(stream: &TcpStream, code: u16, content_type: &str, body: &[u8]) -> std::io::Result<()> {
    respond_with(stream, code, content_type, body, "")
}

/// [`respond`] with `extra` header lines (each ending in CRLF).
fn respond_with(
    mut stream: &TcpStream,
    code: u16,
    content_type: &str,
    body: &[u8],
    extra: &str,
) -> std::io::Result<()> {
    let reason = match code {
        200 => "OK",
        400 => "Bad Request",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        _ => "Service Unavailable",
    };
    let head = format!(
        "HTTP/1.1 {code} {reason}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: \
         no-store\r\nConnection: close\r\nX-Content-Type-Options: nosniff\r\nContent-Security-Policy: \
         default-src 'self'\r\n{}{extra}\r\n",
        body.len(),
        if code == 405 { "Allow: GET\r\n" } else { "" }
    );
    stream.write_all(head.as_bytes())?;
    stream.write_all(body)?;
    stream.flush()?;
    let _ = stream.shutdown(std::net::Shutdown::Write);
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn only_loopback_binds() {
        assert!(check_loopback("127.0.0.1".parse().unwrap()).is_ok());
        assert!(check_loopback("::1".parse().unwrap()).is_ok());
        for bad in ["0.0.0.0", "::", "192.168.1.10", "10.0.0.1"] {
            let e = check_loopback(bad.parse().unwrap()).unwrap_err().to_string();
            assert!(e.contains("loopback only"), "{bad}: {e}");
        }
    }

    #[test]
    fn request_heads() {
        let r = parse_head("GET /history?run=2&since=15 HTTP/1.1\r\nHost: 127.0.0.1:8750\r\nAccept: */*");
        let r = r.unwrap();
        assert_eq!(r.path, "/history");
        assert_eq!(query_value(&r.query, "since"), Some("15"));
        assert_eq!(query_value(&r.query, "run"), Some("2"));
        assert_eq!(query_value(&r.query, "x"), None);
        assert_eq!(r.host.as_deref(), Some("127.0.0.1:8750"));
        assert!(parse_head("GET / FTP/1.0").is_none());
        assert!(parse_head("GET").is_none());
        assert!(parse_head("GET http://x/ HTTP/1.1").is_none());
        assert!(parse_head("\u{0}\u{1}").is_none());
    }

    #[test]
    fn loopback_hosts() {
        for ok in ["127.0.0.1:8750", "localhost:1", "LOCALHOST", "[::1]:8750", "127.3.4.5", "::1"] {
            assert!(loopback_host(ok), "{ok}");
        }
        for bad in ["evil.example:8750", "192.168.0.2:8750", "[fe80::1]:80", "", "localhost.evil.example"] {
            assert!(!loopback_host(bad), "{bad}");
        }
    }

    #[test]
    fn the_token_opens_the_page_from_the_query_the_cookie_or_the_bearer_header() {
        let t = "0123456789abcdef0123456789abcdef";
        let req = |extra: &str, target: &str| {
            parse_head(&format!("GET {target} HTTP/1.1\r\nHost: 127.0.0.1:8750\r\n{extra}")).unwrap()
        };
        assert_eq!(access(&req("", &format!("/?token={t}")), t, 8750), Some(Access::Query));
        assert_eq!(access(&req("", &format!("/history?since=3&token={t}")), t, 8750), Some(Access::Query));
        let cookie = format!("Cookie: other=1; kinefuse_view_8750={t}");
        assert_eq!(access(&req(&cookie, "/state"), t, 8750), Some(Access::Held));
        assert_eq!(access(&req(&format!("Authorization: Bearer {t}"), "/state"), t, 8750), Some(Access::Held));
        // None, a wrong or truncated token, another port's cookie, another scheme.
        assert_eq!(access(&req("", "/state"), t, 8750), None);
        assert_eq!(access(&req("", "/?token=0123456789abcdef0123456789abcdee"), t, 8750), None);
        assert_eq!(access(&req("", "/?token=0123"), t, 8750), None);
        assert_eq!(access(&req(&format!("Cookie: kinefuse_view_8751={t}"), "/state"), t, 8750), None);
        assert_eq!(access(&req(&format!("Authorization: Basic {t}"), "/state"), t, 8750), None);
    }
}
