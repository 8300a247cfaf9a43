//! HTTP byte-range replies as a range-fed client reads them (RFC 9110 section 14): a
//! `Content-Range` value, the boundary of a `multipart/byteranges` content type, and the parts
//! of such a body (section 14.6, RFC 2046 section 5.1). Bytes and strings in, byte ranges out:
//! no I/O, no HTTP types. `dms fetch` reads its replies with it, dms-server's tests check the
//! server's bodies with it (strictly: [`Multipart::irregular`]).

#![deny(clippy::unwrap_used, clippy::expect_used)]

use std::ops::Range;

/// `bytes a-b/len` (or `bytes a-b/*`): the range `a..b+1` and the complete length if given.
/// None for anything else (another unit, `b < a`, `bytes */len`).
///
/// ```
/// use dms_core::byteranges::parse_content_range;
///
/// assert_eq!(parse_content_range("bytes 0-31/100"), Some((0..32, Some(100))));
/// assert_eq!(parse_content_range("bytes 5-5/*"), Some((5..6, None)));
/// assert_eq!(parse_content_range("bytes 9-3/100"), None);
/// ```
pub fn parse_content_range(v: &str) -> Option<(Range<u64>, Option<u64>)> {
    let rest = v.trim().strip_prefix("bytes")?.trim_start();
    let (span, len) = rest.split_once('/')?;
    let (a, b) = span.split_once('-')?;
    let (a, b): (u64, u64) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
    if b < a {
        return None;
    }
    let len = match len.trim() {
        "*" => None,
        l => Some(l.parse().ok()?),
    };
    Some((a..b.checked_add(1)?, len))
}

/// The boundary of a `multipart/byteranges` content type (type and parameter name in any case,
/// the value unquoted). None for any other type or without a boundary.
///
/// ```
/// use dms_core::byteranges::multipart_boundary;
///
/// assert_eq!(multipart_boundary("multipart/byteranges; boundary=abc").as_deref(), Some("abc"));
/// assert_eq!(multipart_boundary("multipart/byteranges;boundary=\"a b\"").as_deref(), Some("a b"));
/// assert_eq!(multipart_boundary("application/octet-stream"), None);
/// ```
pub fn multipart_boundary(content_type: &str) -> Option<String> {
    let (kind, params) = content_type.split_once(';')?;
    if !kind.trim().eq_ignore_ascii_case("multipart/byteranges") {
        return None;
    }
    params.split(';').find_map(|p| {
        let (k, v) = p.split_once('=')?;
        k.trim().eq_ignore_ascii_case("boundary").then(|| v.trim().trim_matches('"').to_owned())
    })
}

/// One part of a `multipart/byteranges` body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part {
    /// The bytes its Content-Range names.
    pub range: Range<u64>,
    /// The complete length its Content-Range gives (None: `*`).
    pub total: Option<u64>,
    /// Its Content-Type, if it has one.
    pub content_type: Option<String>,
    /// The bytes that arrived: all of `range`, or a prefix of it in the last part of a cut body.
    pub data: Vec<u8>,
}

/// A parsed `multipart/byteranges` body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Multipart {
    /// The parts, in body order.
    pub parts: Vec<Part>,
    /// The body ended early: inside a part, its headers or a delimiter, or before the close
    /// delimiter (a cut transfer; the last part keeps the bytes that arrived).
    pub cut: bool,
    /// The first departure from the plain form a server writes (which a client accepts): bytes
    /// before the first delimiter or between a part and the next, anything but CRLF after the
    /// close delimiter, a part header other than Content-Type and Content-Range, a header line
    /// without a colon or not UTF-8, a Content-Range not written `bytes A-B/LEN`.
    pub irregular: Option<String>,
}

impl Multipart {
    fn note(&mut self, what: impl FnOnce() -> String) {
        if self.irregular.is_none() {
            self.irregular = Some(what());
        }
    }
}

/// Why bytes are not a `multipart/byteranges` body.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct MultipartError(pub String);

/// Parses a `multipart/byteranges` body with the given boundary. Each part's length comes from
/// its Content-Range, so boundary-like bytes inside the data are harmless. A body cut short is
/// not an error: it gives the parts that arrived and [`Multipart::cut`].
///
/// ```
/// use dms_core::byteranges::parse_multipart;
///
/// let body = b"--B\r\nContent-Type: application/octet-stream\r\nContent-Range: bytes 0-1/9\r\n\r\nab\r\n\
///              --B\r\nContent-Type: application/octet-stream\r\nContent-Range: bytes 6-8/9\r\n\r\nxyz\r\n--B--\r\n";
/// let m = parse_multipart(body, "B").unwrap();
/// assert_eq!((m.cut, m.irregular), (false, None));
/// assert_eq!((m.parts[1].range.clone(), &m.parts[1].data[..]), (6..9, &b"xyz"[..]));
///
/// let cut = parse_multipart(&body[..body.len() - 11], "B").unwrap();
/// assert!(cut.cut);
/// assert_eq!(cut.parts[1].data, b"x");
/// ```
///
/// # Errors
/// A part without a usable Content-Range, or bytes that are not a multipart body.
pub fn parse_multipart(body: &[u8], boundary: &str) -> Result<Multipart, MultipartError> {
    let delim = format!("--{boundary}");
    let mut m = Multipart { parts: Vec::new(), cut: false, irregular: None };
    let Some(mut at) = find(body, delim.as_bytes(), 0) else {
        if body.len() < delim.len() + 4 {
            m.cut = true;
            return Ok(m);
        }
        return Err(MultipartError("no boundary".into()));
    };
    if at > 0 {
        m.note(|| format!("{at} bytes before the first delimiter"));
    }
    loop {
        at += delim.len();
        match body.get(at..at + 2) {
            Some(b"--") => {
                if body.get(at + 2..) != Some(b"\r\n") {
                    m.note(|| "the close delimiter is not followed by exactly CRLF".into());
                }
                return Ok(m);
            }
            Some(b"\r\n") => at += 2,
            _ => {
                m.cut = true;
                return Ok(m);
            }
        }
        let Some(head_end) = find(body, b"\r\n\r\n", at) else {
            m.cut = true;
            return Ok(m);
        };
        let raw = body.get(at..head_end).unwrap_or_default();
        if std::str::from_utf8(raw).is_err() {
            m.note(|| "part headers that are not UTF-8".into());
        }
        let head = String::from_utf8_lossy(raw);
        let (mut range, mut content_type) = (None, None);
        for line in head.split("\r\n") {
            let Some((k, v)) = line.split_once(':') else {
                m.note(|| format!("a part header line without a colon: {line:?}"));
                continue;
            };
            let k = k.trim();
            if k.eq_ignore_ascii_case("content-range") {
                // The first Content-Range that parses.
                if range.is_none() {
                    range = parse_content_range(v);
                    if let Some((r, total)) = &range {
                        if total.is_none_or(|t| v.trim() != format!("bytes {}-{}/{t}", r.start, r.end - 1)) {
                            m.note(|| format!("Content-Range {:?} not written bytes A-B/LEN", v.trim()));
                        }
                    }
                }
            } else if k.eq_ignore_ascii_case("content-type") {
                content_type.get_or_insert_with(|| v.trim().to_owned());
            } else {
                m.note(|| format!("a part header {k:?}"));
            }
        }
        let (range, total) = range.ok_or_else(|| MultipartError(format!("part without Content-Range: {head:?}")))?;
        let start = head_end + 4;
        let len = usize::try_from(range.end - range.start).map_err(|_| MultipartError("part too long".into()))?;
        let end = start.saturating_add(len);
        let Some(data) = body.get(start..end) else {
            let data = body.get(start..).unwrap_or_default().to_vec();
            m.parts.push(Part { range, total, content_type, data });
            m.cut = true;
            return Ok(m);
        };
        m.parts.push(Part { range, total, content_type, data: data.to_vec() });
        // CRLF, then the next delimiter.
        match find(body, delim.as_bytes(), end) {
            Some(next) => {
                if next != end + 2 || body.get(end..end + 2) != Some(b"\r\n") {
                    m.note(|| format!("{} bytes between a part and the next delimiter", next - end));
                }
                at = next;
            }
            None => {
                m.cut = true;
                return Ok(m);
            }
        }
    }
}

fn find(hay: &[u8], needle: &[u8], from: usize) -> Option<usize> {
    hay.get(from..)?.windows(needle.len()).position(|w| w == needle).map(|p| p + from)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn body(parts: &[(u64, &[u8])], total: u64) -> Vec<u8> {
        let mut b = Vec::new();
        for (i, (off, data)) in parts.iter().enumerate() {
            if i > 0 {
                b.extend_from_slice(b"\r\n");
            }
            let head = format!("--XyZ\r\nContent-Type: application/octet-stream\r\nContent-Range: bytes {}-{}/{total}\r\n\r\n", off, off + data.len() as u64 - 1);
            b.extend_from_slice(head.as_bytes());
            b.extend_from_slice(data);
        }
        b.extend_from_slice(b"\r\n--XyZ--\r\n");
        b
    }

    fn part(offset: u64, data: &[u8], total: u64) -> Part {
        let range = offset..offset + data.len() as u64;
        Part { range, total: Some(total), content_type: Some("application/octet-stream".into()), data: data.to_vec() }
    }

    #[test]
    fn boundary_bytes_inside_data_are_data() {
        let b = body(&[(0, b"ab\r\n--XyZ\r\ncd"), (100, b"zz")], 200);
        let m = parse_multipart(&b, "XyZ").unwrap();
        assert_eq!(m, Multipart { parts: vec![part(0, b"ab\r\n--XyZ\r\ncd", 200), part(100, b"zz", 200)], cut: false, irregular: None });
    }

    #[test]
    fn a_cut_body_keeps_what_arrived() {
        let b = body(&[(0, b"abcdef"), (100, b"0123456789")], 200);
        let cut_at = b.windows(4).position(|w| w == b"0123").unwrap() + 4;
        let m = parse_multipart(&b[..cut_at], "XyZ").unwrap();
        assert!(m.cut);
        assert_eq!(m.parts.len(), 2);
        assert_eq!((m.parts[1].range.clone(), &m.parts[1].data[..]), (100..110, &b"0123"[..]));
        // Every prefix parses (never an error), as cut unless it is the whole body.
        for n in 0..b.len() {
            let m = parse_multipart(&b[..n], "XyZ").unwrap();
            assert!(m.cut || n >= b.len() - 2, "prefix of {n} bytes");
        }
        assert!(parse_multipart(b"", "XyZ").unwrap().cut);
    }

    #[test]
    fn departures_from_the_plain_form_are_named_not_refused() {
        let plain = body(&[(0, b"ab"), (10, b"cd")], 20);
        let cases: [(&[u8], &[u8], &str); 5] = [
            (b"--XyZ\r\n", b"\r\n--XyZ\r\n", "before the first delimiter"),
            (b"Content-Type: application/octet-stream\r\n", b"Content-Type: application/octet-stream\r\nX-Extra: 1\r\n", "X-Extra"),
            (b"bytes 10-11/20", b"bytes 10-11/*", "not written"),
            (b"cd\r\n--XyZ--", b"cd  \r\n--XyZ--", "between a part"),
            (b"--XyZ--\r\n", b"--XyZ--\r\nepilogue", "close delimiter"),
        ];
        for (from, to, what) in cases {
            let at = plain.windows(from.len()).position(|w| w == from).unwrap();
            let b = [&plain[..at], to, &plain[at + from.len()..]].concat();
            let m = parse_multipart(&b, "XyZ").unwrap();
            assert!(!m.cut && m.parts.len() == 2, "{what}");
            assert!(m.irregular.as_deref().is_some_and(|i| i.contains(what)), "{what}: {:?}", m.irregular);
        }
    }

    #[test]
    fn not_multipart() {
        assert!(parse_multipart(b"this is no multipart body at all", "XyZ").is_err());
        assert!(parse_multipart(b"--XyZ\r\nContent-Type: a/b\r\n\r\nab\r\n--XyZ--\r\n", "XyZ").unwrap_err().0.contains("Content-Range"));
        assert_eq!(parse_content_range("items 0-1/2"), None);
    }
}
