//! `Content-Length` framing, read with bounded memory: a header block is at most
//! [`MAX_HEADER_BYTES`], a body at most the reader's limit; a frame over the limit is read
//! through and dropped, so the stream stays in step and the next frame is read whole.

use std::io::{BufRead, Read, Write};

/// The most bytes a frame's body may hold by default (a request names files; it never carries
/// a mesh or an image).
pub const MAX_FRAME_BYTES: usize = 16 << 20;

/// The most bytes of one header block (its lines and the blank line after them).
pub const MAX_HEADER_BYTES: usize = 8 << 10;

/// What [`read_frame`] read.
#[derive(Debug, PartialEq, Eq)]
pub enum Frame {
    /// One frame's body.
    Body(Vec<u8>),
    /// The stream ended between frames.
    Eof,
}

/// A frame that could not be read. After `Header` and `TooLarge` the stream is in step again
/// (the block or the body was read through); after `Truncated` and `Io` it is done.
#[derive(Debug)]
pub enum FrameError {
    /// A header block without a usable `Content-Length` (missing, not a number, repeated, a line
    /// that is not `Name: value`, or the block over [`MAX_HEADER_BYTES`]).
    Header(String),
    /// A body over the limit, read through and dropped.
    TooLarge {
        /// The length declared.
        declared: u64,
        /// The limit.
        limit: usize,
    },
    /// The stream ended inside a frame.
    Truncated,
    /// Reading failed.
    Io(std::io::Error),
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Header(m) => write!(f, "frame header: {m}"),
            Self::TooLarge { declared, limit } => write!(
                f,
                "frame header: Content-Length {declared} is over the limit of {limit} bytes (the body was skipped)"
            ),
            Self::Truncated => write!(f, "the stream ended inside a frame"),
            Self::Io(e) => write!(f, "reading a frame: {e}"),
        }
    }
}

/// Reads one frame from `reader`, its body at most `limit` bytes.
pub fn read_frame<R: BufRead>(reader: &mut R, limit: usize) -> Result<Frame, FrameError> {
    let mut block = Vec::new();
    let mut length: Option<Result<u64, String>> = None;
    let mut problem: Option<String> = None;
    let mut started = false;
    loop {
        let mut line = Vec::new();
        let room = (MAX_HEADER_BYTES + 1).saturating_sub(block.len()) as u64;
        let n = reader
            .by_ref()
            .take(room)
            .read_until(b'\n', &mut line)
            .map_err(FrameError::Io)?;
        if n == 0 {
            return if started {
                Err(FrameError::Truncated)
            } else {
                Ok(Frame::Eof)
            };
        }
        block.extend_from_slice(&line);
        if block.len() > MAX_HEADER_BYTES {
            skip_line(reader)?;
            skip_block(reader)?;
            return Err(FrameError::Header(format!(
                "the header block is over {MAX_HEADER_BYTES} bytes"
            )));
        }
        let text = trim_line_end(&line);
        if text.is_empty() {
            if !started {
                // Blank lines between frames are tolerated.
                continue;
            }
            break;
        }
        started = true;
        let Ok(text) = std::str::from_utf8(text) else {
            problem.get_or_insert_with(|| "a header line is not UTF-8".into());
            continue;
        };
        match text.split_once(':') {
            Some((name, value)) if name.trim().eq_ignore_ascii_case("content-length") => {
                let parsed = value
                    .trim()
                    .parse::<u64>()
                    .map_err(|_| format!("Content-Length '{}' is not a byte count", value.trim()));
                if length.is_some() {
                    problem.get_or_insert_with(|| "Content-Length given twice".into());
                }
                length = Some(parsed);
            }
            Some(_) => {} // Content-Type and other headers: nothing to do with them.
            None => {
                problem.get_or_insert_with(|| {
                    format!("'{}' is not a 'Name: value' header", clip(text))
                });
            }
        }
    }
    let declared = match length {
        None => {
            return Err(FrameError::Header(
                problem.unwrap_or_else(|| "no Content-Length".into()),
            ))
        }
        Some(Err(m)) => return Err(FrameError::Header(m)),
        Some(Ok(n)) => n,
    };
    if problem.is_some() || declared > limit as u64 {
        // The block said how long its body is: read it through, so the next frame is in step.
        let skipped = std::io::copy(&mut reader.by_ref().take(declared), &mut std::io::sink())
            .map_err(FrameError::Io)?;
        if skipped < declared {
            return Err(FrameError::Truncated);
        }
        return Err(match problem {
            Some(p) => FrameError::Header(p),
            None => FrameError::TooLarge { declared, limit },
        });
    }
    let mut body = vec![0; declared as usize];
    reader.read_exact(&mut body).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => FrameError::Truncated,
        _ => FrameError::Io(e),
    })?;
    Ok(Frame::Body(body))
}

/// Writes `value` as one frame and flushes.
pub fn write_frame<W: Write>(writer: &mut W, value: &serde_json::Value) -> std::io::Result<()> {
    let body = serde_json::to_vec(value)?;
    write!(writer, "Content-Length: {}\r\n\r\n", body.len())?;
    writer.write_all(&body)?;
    writer.flush()
}

fn trim_line_end(line: &[u8]) -> &[u8] {
    let line = line.strip_suffix(b"\n").unwrap_or(line);
    line.strip_suffix(b"\r").unwrap_or(line)
}

fn clip(text: &str) -> String {
    text.chars().take(40).collect()
}

/// Reads to the end of the current line, in bounded pieces.
fn skip_line<R: BufRead>(reader: &mut R) -> Result<(), FrameError> {
    loop {
        let buf = reader.fill_buf().map_err(FrameError::Io)?;
        if buf.is_empty() {
            return Ok(());
        }
        match buf.iter().position(|b| *b == b'\n') {
            Some(i) => {
                reader.consume(i + 1);
                return Ok(());
            }
            None => {
                let n = buf.len();
                reader.consume(n);
            }
        }
    }
}

/// Reads through the rest of a header block (to its blank line), line by line.
fn skip_block<R: BufRead>(reader: &mut R) -> Result<(), FrameError> {
    loop {
        let mut line = Vec::new();
        let n = reader
            .by_ref()
            .take(MAX_HEADER_BYTES as u64)
            .read_until(b'\n', &mut line)
            .map_err(FrameError::Io)?;
        if n == 0 || trim_line_end(&line).is_empty() {
            return Ok(());
        }
        if !line.ends_with(b"\n") {
            skip_line(reader)?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(bytes: &[u8], limit: usize) -> Vec<String> {
        let mut r = std::io::BufReader::new(bytes);
        let mut out = Vec::new();
        loop {
            match read_frame(&mut r, limit) {
                Ok(Frame::Eof) => return out,
                Ok(Frame::Body(b)) => out.push(String::from_utf8_lossy(&b).into_owned()),
                Err(e @ (FrameError::Truncated | FrameError::Io(_))) => {
                    out.push(format!("! {e}"));
                    return out;
                }
                Err(e) => out.push(format!("! {e}")),
            }
        }
    }

    #[test]
    fn frames_are_read_and_bad_ones_leave_the_stream_in_step() {
        let mut stream = Vec::new();
        write_frame(&mut stream, &serde_json::json!({"a": 1})).expect("write");
        stream.extend_from_slice(b"Content-Type: x\r\n\r\n");
        stream.extend_from_slice(b"Content-Length: ten\r\n\r\n");
        stream.extend_from_slice(b"Content-Length: 40\r\n\r\n");
        stream.extend_from_slice(&[b'x'; 40]);
        stream.extend_from_slice(b"\nContent-Length: 2\ncontent-type: y\n\n{}");
        stream.extend_from_slice(b"no colon\r\nContent-Length: 2\r\n\r\n[]");
        stream.extend_from_slice(b"Content-Length: 9\r\n\r\n{\"tr");
        let frames = read_all(&stream, 32);
        assert_eq!(frames[0], r#"{"a":1}"#);
        assert!(frames[1].contains("no Content-Length"), "{}", frames[1]);
        assert!(
            frames[2].contains("'ten' is not a byte count"),
            "{}",
            frames[2]
        );
        assert!(frames[3].contains("over the limit of 32"), "{}", frames[3]);
        assert_eq!(frames[4], "{}");
        assert!(frames[5].contains("'no colon' is not"), "{}", frames[5]);
        assert!(frames[6].contains("ended inside a frame"), "{}", frames[6]);
        assert_eq!(frames.len(), 7);
    }

    #[test]
    fn a_header_block_without_end_is_bounded() {
        let mut stream = vec![b'A'; 100_000];
        stream.extend_from_slice(b"\r\n\r\nContent-Length: 2\r\n\r\n[]");
        let frames = read_all(&stream, 32);
        assert!(frames[0].contains("over 8192 bytes"), "{}", frames[0]);
        assert_eq!(frames[1], "[]");
    }
}
