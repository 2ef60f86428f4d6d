//! Who may read and who may drive the dashboard.
//!
//! Four checks, in this order:
//!
//! 1. **Host** (every request). The `Host` header must name the address the
//!    connection arrived on: its IP literal with the server's port, and, when
//!    that address is a loopback address, also `localhost`, `127.0.0.1` and
//!    `[::1]`. Bound to a concrete address, that address is the bound one;
//!    bound to an unspecified address (`0.0.0.0`, `::`), it is the concrete
//!    address of the interface the request came in on (the socket's local
//!    address), so a page opened by this machine's IP address works and a
//!    name that DNS points here (DNS rebinding: `evil.example` resolving to
//!    127.0.0.1) is refused. Other host names are refused too: open the
//!    dashboard by IP address, or by `localhost` on loopback.
//! 2. **Read token** (page, state, events). Bound off loopback, every request
//!    needs the session token (`Authorization: Bearer TOKEN` or
//!    `?token=TOKEN`, since the browser's `EventSource` cannot set headers);
//!    on loopback reads need none.
//! 3. **Same origin** (every `POST`). A browser labels every `fetch` with
//!    `Origin` and `Sec-Fetch-Site`: a request is refused when `Origin` is
//!    present and is not `http://` + the (checked) `Host`, or when
//!    `Sec-Fetch-Site` is present and is not `same-origin`. Clients that are
//!    not browsers send neither and rely on the next two checks.
//! 4. **JSON and the control token** (every `POST`, loopback too). The body
//!    must be declared `Content-Type: application/json` (a cross-origin page
//!    can send `text/plain` or a form without a preflight, never JSON), and
//!    the request must carry the session token in `Authorization: Bearer
//!    TOKEN` (a header, which no cross-origin request can set without a
//!    preflight this server never grants). The served page carries the token
//!    inside its HTML; the same-origin policy keeps other origins from
//!    reading it, and check 1 keeps a rebound name from fetching it.
//!
//! The token is 128 bits from the operating system's generator, made fresh
//! for each session.

use std::net::{IpAddr, SocketAddr};

use rand::RngCore;

/// The outcome of a token check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// The request may proceed.
    Granted,
    /// No token was presented (HTTP 401).
    Missing,
    /// A token was presented and it is wrong (HTTP 403).
    Wrong,
}

/// A fresh token: 128 bits from the operating system's generator, in hex.
pub fn new_token() -> String {
    let mut bytes = [0u8; 16];
    rand::rng().fill_bytes(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Check a request against `expected` (`None`: no token needed). The token
/// may come as `Authorization: Bearer TOKEN` or as a `token=TOKEN` query
/// parameter (the browser's `EventSource` cannot set headers); the header
/// wins over the query. The query is decoded as form encoding does (`+` is a
/// space, `%2B` a plus, names decoded too); the first `token` parameter wins.
pub fn check(expected: Option<&str>, authorization: Option<&str>, query: Option<&str>) -> Access {
    let Some(expected) = expected else {
        return Access::Granted;
    };
    if let Some(header) = bearer(authorization) {
        return compare(Some(header), expected);
    }
    let from_query = query.and_then(|q| {
        form_urlencoded::parse(q.as_bytes())
            .find(|(k, _)| k == "token")
            .map(|(_, v)| v)
    });
    compare(from_query.as_deref(), expected)
}

/// Check a state-changing request: the token must come in the
/// `Authorization: Bearer TOKEN` header (never in the address).
pub fn check_control(expected: &str, authorization: Option<&str>) -> Access {
    compare(bearer(authorization), expected)
}

fn bearer(authorization: Option<&str>) -> Option<&str> {
    authorization.and_then(|h| h.strip_prefix("Bearer ").map(str::trim))
}

fn compare(presented: Option<&str>, expected: &str) -> Access {
    match presented {
        None | Some("") => Access::Missing,
        Some(t) if constant_time_eq(t.as_bytes(), expected.as_bytes()) => Access::Granted,
        Some(_) => Access::Wrong,
    }
}

/// Compare without an early exit on the first differing byte.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Split a `Host` value into its host and optional port (`name`,
/// `name:8470`, `[::1]:8470`, `[::1]`).
fn split_host(host: &str) -> Option<(&str, Option<u16>)> {
    let (name, port) = if let Some(rest) = host.strip_prefix('[') {
        let (inside, after) = rest.split_once(']')?;
        let port = match after {
            "" => None,
            p => Some(p.strip_prefix(':')?),
        };
        (inside, port)
    } else {
        match host.rsplit_once(':') {
            Some((n, p)) if !n.contains(':') => (n, Some(p)),
            Some(_) => return None,
            None => (host, None),
        }
    };
    let port = match port {
        Some(p) => Some(p.parse::<u16>().ok()?),
        None => None,
    };
    (!name.is_empty()).then_some((name, port))
}

/// Whether `host` (a `Host` header value) names `local`, the address the
/// connection arrived on (see the module docs for the names).
pub fn host_allowed(host: &str, local: SocketAddr) -> bool {
    let Some((name, port)) = split_host(host.trim()) else {
        return false;
    };
    if port.unwrap_or(80) != local.port() {
        return false;
    }
    let local_ip = local.ip().to_canonical();
    if name.eq_ignore_ascii_case("localhost") {
        return local_ip.is_loopback();
    }
    match name.parse::<IpAddr>() {
        Ok(ip) => {
            let ip = ip.to_canonical();
            ip == local_ip || (local_ip.is_loopback() && ip.is_loopback())
        }
        Err(_) => false,
    }
}

/// Why a state-changing request is refused before its body is read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// Another origin sent it (HTTP 403).
    CrossOrigin(String),
    /// Not declared as JSON (HTTP 415).
    NotJson(String),
    /// No control token (HTTP 401).
    MissingToken,
    /// A wrong control token (HTTP 403).
    WrongToken,
}

/// The headers of a `POST` that [`check_post`] reads.
#[derive(Debug, Clone, Copy, Default)]
pub struct PostHeaders<'a> {
    /// `Host` (already checked with [`host_allowed`]).
    pub host: &'a str,
    /// `Origin`, if sent.
    pub origin: Option<&'a str>,
    /// `Sec-Fetch-Site`, if sent.
    pub sec_fetch_site: Option<&'a str>,
    /// `Content-Type`, if sent.
    pub content_type: Option<&'a str>,
    /// `Authorization`, if sent.
    pub authorization: Option<&'a str>,
}

/// Checks 3 and 4 of the module docs for a state-changing request.
///
/// # Errors
/// The first [`Refusal`] that applies.
pub fn check_post(token: &str, h: &PostHeaders<'_>) -> Result<(), Refusal> {
    if let Some(site) = h.sec_fetch_site {
        if !site.trim().eq_ignore_ascii_case("same-origin") {
            return Err(Refusal::CrossOrigin(format!(
                "a {site} request cannot control this session (Sec-Fetch-Site: {site})"
            )));
        }
    }
    if let Some(origin) = h.origin {
        let ours = format!("http://{}", h.host.trim());
        if !origin.trim().eq_ignore_ascii_case(&ours) {
            return Err(Refusal::CrossOrigin(format!(
                "a request from {origin} cannot control this session (served at {ours})"
            )));
        }
    }
    let media = h
        .content_type
        .map(|c| c.split(';').next().unwrap_or("").trim());
    if !media.is_some_and(|m| m.eq_ignore_ascii_case("application/json")) {
        return Err(Refusal::NotJson(format!(
            "a command must be sent as Content-Type: application/json (got {})",
            h.content_type.unwrap_or("none")
        )));
    }
    match check_control(token, h.authorization) {
        Access::Granted => Ok(()),
        Access::Missing => Err(Refusal::MissingToken),
        Access::Wrong => Err(Refusal::WrongToken),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_needs_no_token() {
        assert_eq!(check(None, None, None), Access::Granted);
        assert_eq!(
            check(None, Some("Bearer x"), Some("token=y")),
            Access::Granted
        );
    }

    #[test]
    fn missing_wrong_and_right_tokens() {
        let t = "0123abcd";
        assert_eq!(check(Some(t), None, None), Access::Missing);
        assert_eq!(check(Some(t), None, Some("a=1")), Access::Missing);
        assert_eq!(check(Some(t), None, Some("token=")), Access::Missing);
        assert_eq!(
            check(Some(t), Some("Basic 0123abcd"), None),
            Access::Missing
        );
        assert_eq!(check(Some(t), Some("Bearer 0123abce"), None), Access::Wrong);
        assert_eq!(check(Some(t), None, Some("token=0123abc")), Access::Wrong);
        assert_eq!(check(Some(t), None, Some("token=0123abcd0")), Access::Wrong);
        assert_eq!(
            check(Some(t), Some("Bearer 0123abcd"), None),
            Access::Granted
        );
        assert_eq!(
            check(Some(t), None, Some("x=2&token=0123abcd")),
            Access::Granted
        );
        // The header wins over the query.
        assert_eq!(
            check(Some(t), Some("Bearer nope"), Some("token=0123abcd")),
            Access::Wrong
        );
        // Control tokens only come in the header.
        assert_eq!(check_control(t, None), Access::Missing);
        assert_eq!(check_control(t, Some("Bearer 0123abcd")), Access::Granted);
        assert_eq!(check_control(t, Some("Bearer 0123abcD")), Access::Wrong);
    }

    #[test]
    fn query_tokens_are_form_decoded() {
        let t = "0123abcd";
        // Percent-encoded characters of the right token are accepted.
        assert_eq!(
            check(Some(t), None, Some("token=%30123abcd")),
            Access::Granted
        );
        assert_eq!(
            check(Some(t), None, Some("token=0123%61%62cd")),
            Access::Granted
        );
        assert_eq!(
            check(Some(t), None, Some("%74oken=0123abcd")),
            Access::Granted
        );
        // `%2B` is a plus, `+` a space.
        let plus = "ab+cd";
        assert_eq!(
            check(Some(plus), None, Some("token=ab%2Bcd")),
            Access::Granted
        );
        assert_eq!(check(Some(plus), None, Some("token=ab+cd")), Access::Wrong);
        assert_eq!(
            check(Some("ab cd"), None, Some("token=ab+cd")),
            Access::Granted
        );
        // A wrong token, encoded or not, is refused.
        assert_eq!(
            check(Some(t), None, Some("token=%30123abce")),
            Access::Wrong
        );
        assert_eq!(
            check(Some(t), None, Some("token=0123abcd%00")),
            Access::Wrong
        );
        assert_eq!(check(Some(t), None, Some("token=%FF")), Access::Wrong);
        // A missing token is refused.
        assert_eq!(check(Some(t), None, Some("")), Access::Missing);
        assert_eq!(
            check(Some(t), None, Some("tokens=0123abcd")),
            Access::Missing
        );
        assert_eq!(check(Some(t), None, Some("token")), Access::Missing);
        // `token=` inside another parameter's value is not a token parameter.
        assert_eq!(
            check(Some(t), None, Some("x=token%3D0123abcd")),
            Access::Missing
        );
        assert_eq!(
            check(Some(t), None, Some("x=token%3D0123abcd%26token%3D0123abcd")),
            Access::Missing
        );
        assert_eq!(
            check(Some(t), None, Some("x%3Dtoken=0123abcd")),
            Access::Missing
        );
        // Repeated: the first wins.
        assert_eq!(
            check(Some(t), None, Some("token=0123abcd&token=nope")),
            Access::Granted
        );
        assert_eq!(
            check(Some(t), None, Some("token=nope&token=0123abcd")),
            Access::Wrong
        );
        // A header token is taken as it is, never decoded.
        assert_eq!(
            check(Some(t), Some("Bearer %30123abcd"), None),
            Access::Wrong
        );
    }

    #[test]
    fn tokens_are_fresh_hex() {
        let (a, b) = (new_token(), new_token());
        assert_eq!(a.len(), 32);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }

    #[test]
    fn hosts_are_the_arrival_address_and_loopback_names() {
        let lo: SocketAddr = "127.0.0.1:8470".parse().unwrap();
        for ok in [
            "127.0.0.1:8470",
            "localhost:8470",
            "LocalHost:8470",
            "[::1]:8470",
        ] {
            assert!(host_allowed(ok, lo), "{ok}");
        }
        for bad in [
            "evil.example:8470",
            "evil.example",
            "127.0.0.1:8471",
            "127.0.0.1",
            "localhost",
            "10.0.0.5:8470",
            "",
            ":8470",
            "[::1:8470",
            "127.0.0.1:8470:1",
            "localhost.evil.example:8470",
        ] {
            assert!(!host_allowed(bad, lo), "{bad}");
        }
        // Arrived on a LAN address (bound there, or on 0.0.0.0): only that
        // literal, no loopback names.
        let lan: SocketAddr = "10.0.0.5:8470".parse().unwrap();
        assert!(host_allowed("10.0.0.5:8470", lan));
        assert!(!host_allowed("localhost:8470", lan));
        assert!(!host_allowed("127.0.0.1:8470", lan));
        assert!(!host_allowed("lab-pc:8470", lan));
        // IPv6 and IPv4-mapped arrivals.
        let v6: SocketAddr = "[::1]:80".parse().unwrap();
        assert!(host_allowed("[::1]", v6));
        assert!(host_allowed("localhost", v6));
        let mapped: SocketAddr = "[::ffff:10.0.0.5]:8470".parse().unwrap();
        assert!(host_allowed("10.0.0.5:8470", mapped));
    }

    #[test]
    fn posts_need_the_same_origin_json_and_the_token() {
        let t = "0123abcd";
        let good = PostHeaders {
            host: "127.0.0.1:8470",
            origin: Some("http://127.0.0.1:8470"),
            sec_fetch_site: Some("same-origin"),
            content_type: Some("application/json"),
            authorization: Some("Bearer 0123abcd"),
        };
        assert_eq!(check_post(t, &good), Ok(()));
        // A client that is not a browser sends neither Origin nor Sec-Fetch-Site.
        let curl = PostHeaders {
            origin: None,
            sec_fetch_site: None,
            content_type: Some("Application/JSON; charset=utf-8"),
            ..good
        };
        assert_eq!(check_post(t, &curl), Ok(()));
        let evil = PostHeaders {
            origin: Some("http://evil.example"),
            ..curl
        };
        assert!(matches!(check_post(t, &evil), Err(Refusal::CrossOrigin(_))));
        let null = PostHeaders {
            origin: Some("null"),
            ..curl
        };
        assert!(matches!(check_post(t, &null), Err(Refusal::CrossOrigin(_))));
        let other_port = PostHeaders {
            origin: Some("http://127.0.0.1:9999"),
            ..curl
        };
        assert!(matches!(
            check_post(t, &other_port),
            Err(Refusal::CrossOrigin(_))
        ));
        for site in ["cross-site", "same-site", "none"] {
            let h = PostHeaders {
                sec_fetch_site: Some(site),
                ..curl
            };
            assert!(
                matches!(check_post(t, &h), Err(Refusal::CrossOrigin(_))),
                "{site}"
            );
        }
        for ct in [
            None,
            Some("text/plain"),
            Some("application/x-www-form-urlencoded"),
            Some("multipart/form-data; boundary=x"),
            Some("application/jsonx"),
        ] {
            let h = PostHeaders {
                content_type: ct,
                ..curl
            };
            assert!(
                matches!(check_post(t, &h), Err(Refusal::NotJson(_))),
                "{ct:?}"
            );
        }
        let none = PostHeaders {
            authorization: None,
            ..curl
        };
        assert_eq!(check_post(t, &none), Err(Refusal::MissingToken));
        let wrong = PostHeaders {
            authorization: Some("Bearer 0123abce"),
            ..curl
        };
        assert_eq!(check_post(t, &wrong), Err(Refusal::WrongToken));
    }
}
