//! Plumbing shared by the readers and writers: gzip detection by magic bytes, a line reader
//! that reuses one buffer and counts lines, allocation-free number parsing, float formatting
//! that round-trips, and atomic writes.

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Read, Write};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use flate2::Compression;
use flate2::bufread::MultiGzDecoder;
use flate2::write::GzEncoder;

use crate::error::{InferError, ParseError, Result};

/// Longest line a reader accepts. Bounds the memory one line can take, whatever the input
/// (a gzip stream of one endless line, say).
pub(crate) const MAX_LINE_BYTES: usize = 256 << 20;

/// Pre-allocation from a count declared in a file is capped at this many elements; beyond
/// it, vectors grow with the content actually read, so a lying header cannot make a reader
/// allocate more than the input justifies.
pub(crate) const PREALLOC_CAP: usize = 1 << 16;

/// The two magic bytes that open every gzip member (RFC 1952).
const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// Capacity of the buffer between a file and a parser.
const READ_BUFFER: usize = 1 << 16;

/// A reader that is either plain text or a gzip stream, chosen by the first two bytes.
pub(crate) enum MaybeGz<R: BufRead> {
    Plain(R),
    Gz(BufReader<MultiGzDecoder<R>>),
}

impl<R: BufRead> MaybeGz<R> {
    /// Peeks at the first bytes of `reader` and wraps it in a decoder if they are gzip's magic.
    pub(crate) fn new(mut reader: R) -> io::Result<Self> {
        let head = reader.fill_buf()?;
        if head.len() >= 2 && head[..2] == GZIP_MAGIC {
            // `MultiGzDecoder` because `cat a.gz b.gz` is a valid gzip file (`gzip -d` reads
            // every member), and parallel compressors write several members.
            Ok(Self::Gz(BufReader::with_capacity(
                READ_BUFFER,
                MultiGzDecoder::new(reader),
            )))
        } else {
            Ok(Self::Plain(reader))
        }
    }
}

impl<R: BufRead> Read for MaybeGz<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self {
            Self::Plain(r) => r.read(buf),
            Self::Gz(r) => r.read(buf),
        }
    }
}

impl<R: BufRead> BufRead for MaybeGz<R> {
    fn fill_buf(&mut self) -> io::Result<&[u8]> {
        match self {
            Self::Plain(r) => r.fill_buf(),
            Self::Gz(r) => r.fill_buf(),
        }
    }

    fn consume(&mut self, amt: usize) {
        match self {
            Self::Plain(r) => r.consume(amt),
            Self::Gz(r) => r.consume(amt),
        }
    }
}

/// A [`ParseError`] wrapped in [`InferError`].
pub(crate) fn parse_error(file: &str, line: usize, message: impl Into<String>) -> InferError {
    InferError::Parse(ParseError {
        file: file.to_owned(),
        line,
        message: message.into(),
    })
}

/// Line-by-line (or token-by-token) reading of plain or gzip text through one reused buffer.
///
/// Lines are numbered from 1. After the last line, [`Lines::eof_line`] is the number the
/// next line would have had: the line of end-of-file that errors about truncation point at.
pub(crate) struct Lines<R: BufRead> {
    inner: MaybeGz<R>,
    file: String,
    buf: Vec<u8>,
    /// Number of the line in `buf`.
    line: usize,
    /// Token cursor into `buf`.
    pos: usize,
    /// Bounds of the token last returned by [`Lines::next_token`].
    token: (usize, usize),
    eof: bool,
}

impl<R: BufRead> Lines<R> {
    /// Opens `reader` (plain or gzip); `file` names it in errors.
    pub(crate) fn new(reader: R, file: &str) -> Result<Self> {
        let inner = MaybeGz::new(reader).map_err(|e| read_error(file, 1, e))?;
        Ok(Self {
            inner,
            file: file.to_owned(),
            buf: Vec::with_capacity(256),
            line: 0,
            pos: 0,
            token: (0, 0),
            eof: false,
        })
    }

    /// The line number at which the input ended (last line + 1); meaningful after
    /// [`Lines::next_line`] or [`Lines::next_token`] returned `None`.
    pub(crate) fn eof_line(&self) -> usize {
        self.line
    }

    /// An error at line `line` of this file.
    pub(crate) fn error_at(&self, line: usize, message: impl Into<String>) -> InferError {
        parse_error(&self.file, line, message)
    }

    /// Reads the next line into `buf` (without its `\n` or `\r\n`). `false` at end of input.
    fn fill_line(&mut self) -> Result<bool> {
        if self.eof {
            return Ok(false);
        }
        self.buf.clear();
        self.pos = 0;
        self.token = (0, 0);
        self.line += 1;
        let limit = MAX_LINE_BYTES as u64 + 1;
        let n = (&mut self.inner)
            .take(limit)
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| read_error(&self.file, self.line, e))?;
        if n == 0 {
            self.eof = true;
            return Ok(false);
        }
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
            if self.buf.last() == Some(&b'\r') {
                self.buf.pop();
            }
        } else if self.buf.len() > MAX_LINE_BYTES {
            return Err(self.error_at(
                self.line,
                format!("line longer than {} MiB", MAX_LINE_BYTES >> 20),
            ));
        }
        Ok(true)
    }

    /// The next line and its number, or `None` at end of input.
    pub(crate) fn next_line(&mut self) -> Result<Option<(usize, &[u8])>> {
        if self.fill_line()? {
            // Token reading, if it follows, resumes on the next line.
            self.pos = self.buf.len();
            Ok(Some((self.line, &self.buf)))
        } else {
            Ok(None)
        }
    }

    /// The line last read by [`Lines::next_line`], and its number.
    pub(crate) fn current(&self) -> (usize, &[u8]) {
        (self.line, &self.buf)
    }

    /// The token last returned by [`Lines::next_token`], and its line number.
    pub(crate) fn current_token(&self) -> (usize, &[u8]) {
        (self.line, &self.buf[self.token.0..self.token.1])
    }

    /// The next whitespace-separated token and the number of its line, reading on across
    /// line breaks; `None` at end of input.
    pub(crate) fn next_token(&mut self) -> Result<Option<(usize, &[u8])>> {
        loop {
            let buf = &self.buf;
            let mut i = self.pos;
            while i < buf.len() && buf[i].is_ascii_whitespace() {
                i += 1;
            }
            if i < buf.len() {
                let start = i;
                while i < buf.len() && !buf[i].is_ascii_whitespace() {
                    i += 1;
                }
                self.pos = i;
                self.token = (start, i);
                return Ok(Some((self.line, &self.buf[start..i])));
            }
            if !self.fill_line()? {
                return Ok(None);
            }
        }
    }
}

/// An I/O error while reading. Corrupt compressed data is a malformed file (a parse error at
/// the line being read); anything else is the operating system's error.
fn read_error(file: &str, line: usize, e: io::Error) -> InferError {
    match e.kind() {
        io::ErrorKind::InvalidData | io::ErrorKind::InvalidInput | io::ErrorKind::UnexpectedEof => {
            parse_error(
                file,
                line,
                format!("unreadable input (corrupt gzip data?): {e}"),
            )
        }
        _ => InferError::Io {
            path: file.into(),
            source: e,
        },
    }
}

/// Opens `path` for reading, buffered.
pub(crate) fn open(path: &Path) -> Result<BufReader<File>> {
    let f = File::open(path).map_err(|source| InferError::Io {
        path: path.to_owned(),
        source,
    })?;
    Ok(BufReader::with_capacity(READ_BUFFER, f))
}

/// The whitespace-separated tokens of a line.
pub(crate) fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(u8::is_ascii_whitespace)
        .filter(|t| !t.is_empty())
}

/// Whether a line is blank or a comment: its first non-blank byte is `c`. (No keyword and no
/// number of the formats read here starts with `c`.)
pub(crate) fn is_blank_or_comment(line: &[u8]) -> bool {
    match line.iter().find(|b| !b.is_ascii_whitespace()) {
        None => true,
        Some(&b) => b == b'c',
    }
}

/// A token for an error message: lossy UTF-8, at most 40 characters.
pub(crate) fn show(token: &[u8]) -> String {
    let s = String::from_utf8_lossy(token);
    if s.chars().count() > 40 {
        let mut t: String = s.chars().take(40).collect();
        t.push('…');
        t
    } else {
        s.into_owned()
    }
}

/// A non-negative decimal integer (digits only), or `None` if the token is not one or
/// overflows `u64`.
#[inline]
pub(crate) fn parse_u64(token: &[u8]) -> Option<u64> {
    if token.is_empty() || token.len() > 20 {
        return None;
    }
    let mut v: u64 = 0;
    for &b in token {
        let d = b.wrapping_sub(b'0');
        if d > 9 {
            return None;
        }
        v = v.checked_mul(10)?.checked_add(d as u64)?;
    }
    Some(v)
}

/// A finite decimal number (`12`, `-0.5`, `1e-3`). Rust's `f64` parser also accepts `inf`,
/// `infinity` and `nan`; those, and literals that overflow to ±∞, are rejected here.
#[inline]
pub(crate) fn parse_finite(token: &[u8]) -> std::result::Result<f64, String> {
    let v = std::str::from_utf8(token)
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .ok_or_else(|| format!("expected a number, found `{}`", show(token)))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("expected a finite number, found `{}`", show(token)))
    }
}

/// Formats a float so that parsing the text gives back the same bits: whole numbers below
/// 10¹⁶ as integers (`3`, `-0`), everything else in Rust's shortest round-trip form (`0.1`,
/// `1e-7`, `2.5e20`).
pub(crate) struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let x = self.0;
        if x.fract() == 0.0 && x.abs() < 1e16 {
            write!(f, "{x}")
        } else {
            write!(f, "{x:?}")
        }
    }
}

/// Distinguishes temporary files of concurrent writes from the same process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `path` atomically: the content goes to a temporary file in the same folder, which
/// is flushed, synced and then renamed over `path`, so readers never see a half-written file
/// and a failed write leaves any previous file intact. A path ending in `.gz` is written
/// gzip-compressed.
pub(crate) fn write_atomic(
    path: &Path,
    body: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<()> {
    let io_err = |source: io::Error| InferError::Io {
        path: path.to_owned(),
        source,
    };
    let name = path.file_name().ok_or_else(|| {
        io_err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "the path does not name a file",
        ))
    })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(
        ".tmp-{}-{}",
        std::process::id(),
        TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = dir.join(tmp_name);
    let gz = path.extension().is_some_and(|e| e == "gz");

    let result = (|| -> io::Result<()> {
        let file = File::options().write(true).create_new(true).open(&tmp)?;
        let mut out = BufWriter::with_capacity(READ_BUFFER, file);
        let file = if gz {
            let mut enc = GzEncoder::new(out, Compression::default());
            body(&mut enc)?;
            enc.finish()?.into_inner().map_err(|e| e.into_error())?
        } else {
            body(&mut out)?;
            out.into_inner().map_err(|e| e.into_error())?
        };
        file.sync_all()?;
        drop(file);
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_err(e));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integers() {
        assert_eq!(parse_u64(b"0"), Some(0));
        assert_eq!(parse_u64(b"18446744073709551615"), Some(u64::MAX));
        assert_eq!(parse_u64(b"18446744073709551616"), None);
        assert_eq!(parse_u64(b"-1"), None);
        assert_eq!(parse_u64(b"+1"), None);
        assert_eq!(parse_u64(b"1.0"), None);
        assert_eq!(parse_u64(b""), None);
    }

    #[test]
    fn finite_numbers() {
        assert_eq!(parse_finite(b"-0.5"), Ok(-0.5));
        assert_eq!(parse_finite(b"1e-3"), Ok(1e-3));
        for bad in [
            &b"inf"[..],
            b"-inf",
            b"nan",
            b"NaN",
            b"infinity",
            b"1e400",
            b"1,5",
            b"x",
        ] {
            assert!(parse_finite(bad).is_err(), "{}", show(bad));
        }
    }

    #[test]
    fn number_formatting_round_trips() {
        for x in [
            0.0,
            -0.0,
            3.0,
            -7.0,
            0.1,
            1.0 / 3.0,
            1e-7,
            2.5e20,
            9.999999999999998e15,
            1e16,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
        ] {
            let s = Num(x).to_string();
            let y: f64 = s.parse().unwrap();
            assert_eq!(x.to_bits(), y.to_bits(), "{x} → {s}");
        }
        assert_eq!(Num(3.0).to_string(), "3");
    }

    #[test]
    fn lines_and_tokens() {
        let text = b"a b\r\n\n  c\td  \nlast";
        let mut l = Lines::new(&text[..], "t").unwrap();
        assert_eq!(l.next_line().unwrap(), Some((1, &b"a b"[..])));
        assert_eq!(l.next_line().unwrap(), Some((2, &b""[..])));
        assert_eq!(l.next_token().unwrap(), Some((3, &b"c"[..])));
        assert_eq!(l.next_token().unwrap(), Some((3, &b"d"[..])));
        assert_eq!(l.next_token().unwrap(), Some((4, &b"last"[..])));
        assert_eq!(l.next_token().unwrap(), None);
        assert_eq!(l.eof_line(), 5);
        assert_eq!(l.next_line().unwrap(), None);
        assert_eq!(l.eof_line(), 5);
    }
}
