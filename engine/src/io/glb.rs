//! GLB (binary glTF 2.0) of a fused surface, written with the `gltf` crates: positions in mm
//! under a node scaled by 0.001 (glTF's unit is the metre, so viewers show the true size while
//! the data stay in the scan's millimetres), unit normals, per-vertex colour (quality or a
//! deviation map), u32 indices, a double-sided matte material, and the scan's metadata in the
//! asset's and the mesh's `extras`.

use std::borrow::Cow;
use std::path::Path;

use gltf_json as json;
use json::validation::{Checked, USize64};
use serde::Serialize;

use crate::fsutil;
use crate::fuse::SurfaceMesh;
use crate::{Error, Result};

/// What the colours of a GLB show.
#[derive(Debug, Clone, PartialEq)]
pub enum VertexColours {
    /// Decoding quality and weight: dark where the scan is weak, white where it is strong.
    Quality,
    /// Signed deviation from a reference per vertex (mm), blue below, green on, red above,
    /// saturated at ± `range_mm`.
    Deviation {
        /// Per vertex, mm.
        deviation_mm: Vec<f32>,
        /// Saturation, mm.
        range_mm: f32,
    },
}

/// The scan's metadata, written into the GLB's `extras`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScanMetadata {
    /// Always `"mm"`: the positions' unit (the node's 0.001 scale makes them metres).
    pub units: String,
    /// The frame the positions are in (for example `arch`).
    pub frame: String,
    /// The captures fused (their manifests).
    pub captures: Vec<String>,
    /// RMS deviation from the ground truth or a reference, when known (mm).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trueness_rms_mm: Option<f64>,
    /// Voxel side of the fusion (µm).
    pub voxel_um: f64,
    /// What the vertex colours show.
    pub colours: String,
}

impl ScanMetadata {
    /// A mesh fused from the views of `captures` at `voxel_um`, in the arch frame (mm), its
    /// colours the decoding quality and fusion weight.
    pub fn fused_quality(captures: &[std::path::PathBuf], voxel_um: f64) -> Self {
        Self {
            units: "mm".into(),
            frame: "arch".into(),
            captures: captures.iter().map(|m| m.display().to_string()).collect(),
            trueness_rms_mm: None,
            voxel_um,
            colours: "decoding quality and fusion weight: dark weak, white strong".into(),
        }
    }
}

/// Grey from dark (quality 0) to white (quality 1).
pub fn quality_colour(q: f32) -> [f32; 3] {
    let v = 0.25 + 0.75 * q.clamp(0.0, 1.0);
    [v, v, v]
}

/// Blue (−range) through green (0) to red (+range).
pub fn deviation_colour(d: f32, range: f32) -> [f32; 3] {
    let t = (d / range.max(1e-9)).clamp(-1.0, 1.0);
    if t < 0.0 {
        [0.0, 1.0 + t, -t]
    } else {
        [t, 1.0 - t, 0.0]
    }
}

fn raw(value: &impl Serialize) -> Result<json::Extras> {
    let text = serde_json::to_string(value)
        .map_err(|e| Error::Internal(format!("GLB extras not serialisable: {e}")))?;
    serde_json::value::RawValue::from_string(text)
        .map(Some)
        .map_err(|e| Error::Internal(format!("GLB extras: {e}")))
}

/// Appends `bytes` to `bin` as a buffer view (4-byte aligned) and returns its index.
fn view(
    root: &mut json::Root,
    bin: &mut Vec<u8>,
    bytes: &[u8],
    target: json::buffer::Target,
) -> json::Index<json::buffer::View> {
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let offset = bin.len();
    bin.extend_from_slice(bytes);
    root.push(json::buffer::View {
        buffer: json::Index::new(0),
        byte_length: USize64::from(bytes.len()),
        byte_offset: Some(USize64::from(offset)),
        byte_stride: None,
        name: None,
        target: Some(Checked::Valid(target)),
        extensions: None,
        extras: None,
    })
}

/// An accessor of `count` elements of `type_` f32 (or u32 for indices) in `view`.
fn accessor(
    root: &mut json::Root,
    view: json::Index<json::buffer::View>,
    count: usize,
    (type_, component): (json::accessor::Type, json::accessor::ComponentType),
    bounds: Option<([f32; 3], [f32; 3])>,
) -> json::Index<json::Accessor> {
    root.push(json::Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64::from(count),
        component_type: Checked::Valid(json::accessor::GenericComponentType(component)),
        extensions: None,
        extras: None,
        type_: Checked::Valid(type_),
        min: bounds.map(|(lo, _)| json::Value::from(lo.to_vec())),
        max: bounds.map(|(_, hi)| json::Value::from(hi.to_vec())),
        name: None,
        normalized: false,
        sparse: None,
    })
}

/// Writes `surface` as GLB to `path` atomically, coloured by `colours`, with `meta`.
pub fn write_glb(
    path: &Path,
    surface: &SurfaceMesh,
    colours: &VertexColours,
    meta: &ScanMetadata,
) -> Result<()> {
    let m = &surface.mesh;
    if m.triangles.is_empty() {
        return Err(Error::Usage(format!(
            "{}: the mesh has no triangles to write",
            path.display()
        )));
    }
    if let VertexColours::Deviation { deviation_mm, .. } = colours {
        if deviation_mm.len() != m.vertices.len() {
            return Err(Error::Internal(format!(
                "{} deviations for {} vertices",
                deviation_mm.len(),
                m.vertices.len()
            )));
        }
    }
    let positions: Vec<[f32; 3]> = m
        .vertices
        .iter()
        .map(|v| [v.x as f32, v.y as f32, v.z as f32])
        .collect();
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in &positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    // glTF wants unit normals: a vertex without one (no face area) faces +z.
    let normals: Vec<[f32; 3]> = surface
        .normals
        .iter()
        .map(|n| {
            let v = [n.x as f32, n.y as f32, n.z as f32];
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if len > 0.5 {
                [v[0] / len, v[1] / len, v[2] / len]
            } else {
                [0.0, 0.0, 1.0]
            }
        })
        .collect();
    let colour: Vec<[f32; 3]> = match colours {
        VertexColours::Quality => surface.quality.iter().map(|q| quality_colour(*q)).collect(),
        VertexColours::Deviation {
            deviation_mm,
            range_mm,
        } => deviation_mm
            .iter()
            .map(|d| deviation_colour(*d, *range_mm))
            .collect(),
    };
    let indices: Vec<u32> = m.triangles.iter().flatten().copied().collect();

    use json::accessor::{ComponentType as C, Type as T};
    use json::buffer::Target;
    let mut root = json::Root::default();
    let mut bin = Vec::new();
    let n = positions.len();
    let pv = view(
        &mut root,
        &mut bin,
        bytemuck::cast_slice(&positions),
        Target::ArrayBuffer,
    );
    let pa = accessor(&mut root, pv, n, (T::Vec3, C::F32), Some((lo, hi)));
    let nv = view(
        &mut root,
        &mut bin,
        bytemuck::cast_slice(&normals),
        Target::ArrayBuffer,
    );
    let na = accessor(&mut root, nv, n, (T::Vec3, C::F32), None);
    let cv = view(
        &mut root,
        &mut bin,
        bytemuck::cast_slice(&colour),
        Target::ArrayBuffer,
    );
    let ca = accessor(&mut root, cv, n, (T::Vec3, C::F32), None);
    let iv = view(
        &mut root,
        &mut bin,
        bytemuck::cast_slice(&indices),
        Target::ElementArrayBuffer,
    );
    let ia = accessor(&mut root, iv, indices.len(), (T::Scalar, C::U32), None);
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    root.push(json::Buffer {
        byte_length: USize64::from(bin.len()),
        name: None,
        uri: None,
        extensions: None,
        extras: None,
    });
    let material = root.push(json::Material {
        double_sided: true,
        pbr_metallic_roughness: json::material::PbrMetallicRoughness {
            metallic_factor: json::material::StrengthFactor(0.0),
            roughness_factor: json::material::StrengthFactor(0.8),
            ..Default::default()
        },
        ..Default::default()
    });
    let mut attributes = std::collections::BTreeMap::new();
    attributes.insert(Checked::Valid(json::mesh::Semantic::Positions), pa);
    attributes.insert(Checked::Valid(json::mesh::Semantic::Normals), na);
    attributes.insert(Checked::Valid(json::mesh::Semantic::Colors(0)), ca);
    let extras = raw(meta)?;
    let mesh = root.push(json::Mesh {
        extensions: None,
        extras: extras.clone(),
        name: Some("scan".into()),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: None,
            indices: Some(ia),
            material: Some(material),
            mode: Checked::Valid(json::mesh::Mode::Triangles),
            targets: None,
        }],
        weights: None,
    });
    let node = root.push(json::Node {
        mesh: Some(mesh),
        name: Some(format!("scan ({} frame, mm)", meta.frame)),
        scale: Some([0.001; 3]),
        ..Default::default()
    });
    let scene = root.push(json::Scene {
        extensions: None,
        extras: None,
        name: Some("arch3d".into()),
        nodes: vec![node],
    });
    root.scene = Some(scene);
    root.asset = json::Asset {
        generator: Some(format!("arch3d {}", env!("CARGO_PKG_VERSION"))),
        extras,
        ..Default::default()
    };
    let text = root
        .to_vec()
        .map_err(|e| Error::Internal(format!("GLB document: {e}")))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0, // to_writer computes it
        },
        json: Cow::Owned(text),
        bin: Some(Cow::Owned(bin)),
    };
    fsutil::write_atomic(path, |w| {
        glb.to_writer(w)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}
