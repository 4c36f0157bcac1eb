//! GLB import: the triangles of every mesh primitive with positions, normals and colours, read
//! from the binary chunk with every offset, length and count checked against it (a broken
//! buffer is an error that names the accessor, never a panic or a read past the end).

use std::path::Path;

use gltf_json as json;
use json::accessor::{ComponentType, Type};
use json::validation::Checked;

use crate::{Error, Result};

/// What a GLB's primitives hold, concatenated (indices offset accordingly).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GlbMesh {
    /// Positions as stored (arch3d writes mm under a node scaled to metres).
    pub positions: Vec<[f32; 3]>,
    /// Normals, when every primitive has them.
    pub normals: Option<Vec<[f32; 3]>>,
    /// `COLOR_0` (RGB, float), when every primitive has it.
    pub colours: Option<Vec<[f32; 3]>>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

const MAGIC: &[u8; 4] = b"glTF";
const JSON_CHUNK: u32 = 0x4E4F_534A;
const BIN_CHUNK: u32 = 0x004E_4942;

/// Reads the triangle primitives of the GLB `bytes` (from `path`, for errors).
pub fn read_glb(path: &Path, bytes: &[u8]) -> Result<GlbMesh> {
    let bad = |field: &str, m: String| Error::invalid(path, field, m);
    let word = |at: usize| -> Result<u32> {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .ok_or_else(|| {
                bad(
                    "header",
                    format!("ends at byte {} inside a header", bytes.len()),
                )
            })
    };
    if bytes.get(..4) != Some(MAGIC.as_slice()) {
        return Err(bad("magic", "not a GLB file (no 'glTF' magic)".into()));
    }
    if word(4)? != 2 {
        return Err(bad("version", format!("glTF {} (2 is read)", word(4)?)));
    }
    let declared = word(8)? as usize;
    if declared > bytes.len() {
        return Err(bad(
            "length",
            format!(
                "the header declares {declared} bytes, the file has {}",
                bytes.len()
            ),
        ));
    }
    let mut at = 12;
    let (mut json_chunk, mut bin) = (None, None);
    while at + 8 <= declared {
        let (len, kind) = (word(at)? as usize, word(at + 4)?);
        let body = bytes.get(at + 8..at + 8 + len).ok_or_else(|| {
            bad(
                "chunk",
                format!("a chunk of {len} bytes at byte {at} runs past the end"),
            )
        })?;
        match kind {
            JSON_CHUNK if json_chunk.is_none() => json_chunk = Some(body),
            BIN_CHUNK if bin.is_none() => bin = Some(body),
            _ => {}
        }
        at += 8 + len.div_ceil(4) * 4;
    }
    let json_chunk = json_chunk.ok_or_else(|| bad("chunk", "no JSON chunk".into()))?;
    let root = json::Root::from_slice(json_chunk).map_err(|e| bad("JSON", e.to_string()))?;
    let bin = bin.unwrap_or(&[]);
    let mut out = GlbMesh::default();
    let (mut normals, mut colours) = (Some(Vec::new()), Some(Vec::new()));
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let here = format!("meshes[{m}].primitives[{p}]");
            if prim.mode != Checked::Valid(json::mesh::Mode::Triangles) {
                continue;
            }
            let attribute = |s: json::mesh::Semantic| prim.attributes.get(&Checked::Valid(s));
            let position = attribute(json::mesh::Semantic::Positions)
                .ok_or_else(|| bad(&here, "no POSITION attribute".into()))?;
            let base = out.positions.len() as u32;
            let positions = vec3(path, &root, bin, position.value())?;
            let n = positions.len();
            out.positions.extend(positions);
            for (kind, list) in [
                (json::mesh::Semantic::Normals, &mut normals),
                (json::mesh::Semantic::Colors(0), &mut colours),
            ] {
                match (attribute(kind), list.as_mut()) {
                    (Some(a), Some(l)) => {
                        let v = vec3(path, &root, bin, a.value())?;
                        if v.len() != n {
                            return Err(bad(
                                &format!("accessors[{}]", a.value()),
                                format!("{} values for {n} positions", v.len()),
                            ));
                        }
                        l.extend(v);
                    }
                    _ => *list = None,
                }
            }
            let indices = match &prim.indices {
                Some(i) => indices(path, &root, bin, i.value())?,
                None => (0..n as u32).collect(),
            };
            if indices.len() % 3 != 0 {
                return Err(bad(
                    &here,
                    format!("{} indices: not whole triangles", indices.len()),
                ));
            }
            if let Some(i) = indices.iter().find(|&&i| i as usize >= n) {
                return Err(bad(&here, format!("index {i} of {n} vertices")));
            }
            out.triangles.extend(
                indices
                    .chunks_exact(3)
                    .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
            );
        }
    }
    if out.positions.is_empty() {
        return Err(bad("meshes", "no triangle primitive with positions".into()));
    }
    out.normals = normals;
    out.colours = colours;
    Ok(out)
}

/// The bytes of accessor `index` as (element count, element size, stride, bytes from the first).
fn accessor_bytes<'b>(
    path: &Path,
    root: &json::Root,
    bin: &'b [u8],
    index: usize,
    expect: (Type, &[ComponentType]),
) -> Result<(usize, usize, ComponentType, &'b [u8])> {
    let field = format!("accessors[{index}]");
    let bad = |m: String| Error::invalid(path, &field, m);
    let a = root
        .accessors
        .get(index)
        .ok_or_else(|| bad("missing".into()))?;
    let component = match a.component_type {
        Checked::Valid(c) if expect.1.contains(&c.0) => c.0,
        _ => return Err(bad("unexpected component type".into())),
    };
    if a.type_ != Checked::Valid(expect.0) {
        return Err(bad(format!("type {:?}, {:?} expected", a.type_, expect.0)));
    }
    let view_index = a
        .buffer_view
        .ok_or_else(|| bad("no buffer view (sparse accessors are not read)".into()))?;
    let view = root
        .buffer_views
        .get(view_index.value())
        .ok_or_else(|| bad(format!("buffer view {} missing", view_index.value())))?;
    if view.buffer.value() != 0 {
        return Err(bad("data outside the GLB's binary chunk".into()));
    }
    let components = match expect.0 {
        Type::Vec3 => 3,
        _ => 1,
    };
    let element = components * component.size();
    let stride = view.byte_stride.map_or(element, |s| s.0);
    let count = a.count.0 as usize;
    let view_start = view.byte_offset.map_or(0, |o| o.0 as usize);
    let view_len = view.byte_length.0 as usize;
    let start = a.byte_offset.map_or(0, |o| o.0 as usize);
    let need = if count == 0 {
        0
    } else {
        start + (count - 1) * stride + element
    };
    if stride < element || need > view_len || view_start + view_len > bin.len() {
        return Err(bad(format!(
            "{count} elements of {element} bytes (stride {stride}) from byte {start} of a {view_len}-byte view at {view_start}: beyond the {}-byte buffer",
            bin.len()
        )));
    }
    Ok((
        count,
        stride,
        component,
        &bin[view_start + start..view_start + view_len],
    ))
}

fn vec3(path: &Path, root: &json::Root, bin: &[u8], index: usize) -> Result<Vec<[f32; 3]>> {
    let (count, stride, _, data) =
        accessor_bytes(path, root, bin, index, (Type::Vec3, &[ComponentType::F32]))?;
    let f = |b: &[u8], k: usize| {
        f32::from_le_bytes([b[4 * k], b[4 * k + 1], b[4 * k + 2], b[4 * k + 3]])
    };
    let out: Vec<[f32; 3]> = (0..count)
        .map(|i| {
            let e = &data[i * stride..i * stride + 12];
            [f(e, 0), f(e, 1), f(e, 2)]
        })
        .collect();
    if out.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            path,
            format!("accessors[{index}]"),
            "a value that is not a finite number",
        ));
    }
    Ok(out)
}

fn indices(path: &Path, root: &json::Root, bin: &[u8], index: usize) -> Result<Vec<u32>> {
    let kinds = [ComponentType::U8, ComponentType::U16, ComponentType::U32];
    let (count, stride, component, data) =
        accessor_bytes(path, root, bin, index, (Type::Scalar, &kinds))?;
    Ok((0..count)
        .map(|i| {
            let e = &data[i * stride..];
            match component {
                ComponentType::U8 => u32::from(e[0]),
                ComponentType::U16 => u32::from(u16::from_le_bytes([e[0], e[1]])),
                _ => u32::from_le_bytes([e[0], e[1], e[2], e[3]]),
            }
        })
        .collect())
}
