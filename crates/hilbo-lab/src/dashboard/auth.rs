//! The dashboard's access token: required on every request (page, data and
//! control) when the server is bound off loopback, never on loopback.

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
/// parameter (the browser's `EventSource` cannot set headers).
pub fn check(expected: Option<&str>, authorization: Option<&str>, query: Option<&str>) -> Access {
    let Some(expected) = expected else {
        return Access::Granted;
    };
    let from_header = authorization.and_then(|h| h.strip_prefix("Bearer ").map(str::trim));
    let from_query = query.and_then(|q| {
        q.split('&')
            .filter_map(|kv| kv.split_once('='))
            .find(|(k, _)| *k == "token")
            .map(|(_, v)| v)
    });
    match from_header.or(from_query) {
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
    }

    #[test]
    fn tokens_are_fresh_hex() {
        let (a, b) = (new_token(), new_token());
        assert_eq!(a.len(), 32);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }
}
