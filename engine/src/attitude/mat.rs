//! MATLAB 5.0 MAT files, as far as IMU logs need them: numeric matrices (double, single and
//! integer classes, real) by name, each element possibly zlib-compressed. Everything read is
//! checked against the file's length, and a compressed element may inflate to at most
//! [`MAX_INFLATED_BYTES`].

use std::collections::BTreeMap;
use std::path::Path;

use crate::{fsutil, Error, Result};

/// The most bytes one compressed element may inflate to.
pub const MAX_INFLATED_BYTES: usize = 512 << 20;

/// A numeric matrix: its rows, columns and values column-major (MATLAB's order), as f64.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Values, column after column.
    pub data: Vec<f64>,
}

impl Matrix {
    /// Row `r`'s value in column `c`.
    pub fn at(&self, r: usize, c: usize) -> f64 {
        self.data[c * self.rows + r]
    }
}

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// Reads every numeric matrix of the MAT file at `path` (other variables are skipped).
pub fn read_mat(path: &Path) -> Result<BTreeMap<String, Matrix>> {
    let bytes = fsutil::read_limited(path, 1 << 30)?;
    if bytes.len() < 128 || !bytes.starts_with(b"MATLAB 5.0 MAT-file") {
        return Err(Error::invalid(path, "header", "not a MATLAB 5.0 MAT file"));
    }
    if &bytes[126..128] != b"IM" {
        return Err(Error::invalid(
            path,
            "header",
            "not little-endian (big-endian MAT files are not read)",
        ));
    }
    let mut out = BTreeMap::new();
    let mut at = 128;
    while at + 8 <= bytes.len() {
        let (kind, size, body) = tag(path, &bytes, at)?;
        at = body + size + if kind == MI_COMPRESSED { 0 } else { pad8(size) };
        let inflated;
        let (kind, element) = if kind == MI_COMPRESSED {
            inflated = miniz_oxide::inflate::decompress_to_vec_zlib_with_limit(
                &bytes[body..body + size],
                MAX_INFLATED_BYTES,
            )
            .map_err(|e| Error::invalid(path, "compressed element", format!("{e:?}")))?;
            let (k, s, b) = tag(path, &inflated, 0)?;
            (k, &inflated[b..b + s])
        } else {
            (kind, &bytes[body..body + size])
        };
        if kind == MI_MATRIX {
            if let Some((name, m)) = matrix(path, element)? {
                out.insert(name, m);
            }
        }
    }
    Ok(out)
}

fn pad8(n: usize) -> usize {
    (8 - n % 8) % 8
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// The data element tag at `at`: its type, its size and where its data start (a small element
/// packs its size into the tag's upper half and its data into the next four bytes).
fn tag(path: &Path, b: &[u8], at: usize) -> Result<(u32, usize, usize)> {
    if at + 8 > b.len() {
        return Err(Error::invalid(path, "element", "a tag runs past the end"));
    }
    let first = u32_at(b, at);
    let (kind, size, body) = if first >> 16 != 0 {
        (first & 0xFFFF, (first >> 16) as usize, at + 4)
    } else {
        (first, u32_at(b, at + 4) as usize, at + 8)
    };
    if body + size > b.len() {
        return Err(Error::invalid(
            path,
            "element",
            format!("{size} bytes of type {kind} run past the end"),
        ));
    }
    Ok((kind, size, body))
}

/// A miMATRIX element's name and values, when it is a real numeric matrix.
fn matrix(path: &Path, e: &[u8]) -> Result<Option<(String, Matrix)>> {
    let (_, flags_size, flags_at) = tag(path, e, 0)?;
    if flags_size < 4 {
        return Err(Error::invalid(path, "array flags", "too short"));
    }
    let flags = u32_at(e, flags_at);
    let class = flags & 0xFF;
    let complex = flags & 0x800 != 0;
    let mut at = flags_at + flags_size + pad8(flags_size);
    let (dk, ds, db) = tag(path, e, at)?;
    if dk != MI_INT32 || ds % 4 != 0 {
        return Err(Error::invalid(path, "dimensions", "not int32 values"));
    }
    let dims: Vec<usize> = (0..ds / 4)
        .map(|k| u32_at(e, db + 4 * k) as usize)
        .collect();
    at = next(db, ds, e.len());
    let (_, ns, nb) = tag(path, e, at)?;
    let name = String::from_utf8_lossy(&e[nb..nb + ns]).into_owned();
    at = next(nb, ns, e.len());
    // Classes 6 (double) to 15 (uint64) are numeric; char, cell, struct and the rest are skipped.
    if !(6..=15).contains(&class) || complex || dims.len() != 2 {
        return Ok(None);
    }
    let (rk, rs, rb) = tag(path, e, at)?;
    let data = numbers(path, &name, rk, &e[rb..rb + rs])?;
    if data.len() != dims[0] * dims[1] {
        return Err(Error::invalid(
            path,
            &name,
            format!("{} values for a {}x{} matrix", data.len(), dims[0], dims[1]),
        ));
    }
    Ok(Some((
        name,
        Matrix {
            rows: dims[0],
            cols: dims[1],
            data,
        },
    )))
}

fn next(body: usize, size: usize, len: usize) -> usize {
    // A small element's data sit in its tag's 8 bytes.
    if size <= 4 && body % 8 == 4 {
        (body + 4).min(len)
    } else {
        (body + size + pad8(size)).min(len)
    }
}

fn numbers(path: &Path, name: &str, kind: u32, b: &[u8]) -> Result<Vec<f64>> {
    let each = |n: usize, f: &dyn Fn(&[u8]) -> f64| b.chunks_exact(n).map(f).collect();
    Ok(match kind {
        MI_DOUBLE => each(8, &|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))),
        MI_SINGLE => each(4, &|c| {
            f64::from(f32::from_le_bytes(c.try_into().unwrap_or([0; 4])))
        }),
        MI_INT8 => each(1, &|c| f64::from(c[0] as i8)),
        MI_UINT8 => each(1, &|c| f64::from(c[0])),
        MI_INT16 => each(2, &|c| f64::from(i16::from_le_bytes([c[0], c[1]]))),
        MI_UINT16 => each(2, &|c| f64::from(u16::from_le_bytes([c[0], c[1]]))),
        MI_INT32 => each(4, &|c| {
            f64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        }),
        MI_UINT32 => each(4, &|c| {
            f64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        }),
        MI_INT64 => each(8, &|c| {
            i64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f64
        }),
        MI_UINT64 => each(8, &|c| {
            u64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f64
        }),
        _ => {
            return Err(Error::invalid(
                path,
                name,
                format!("data of MAT type {kind}, not a number type"),
            ))
        }
    })
}
