//! The contract checks on real and on deliberately altered shaders: the generated contract is
//! what naga reads from each shader, the host agrees with it, and an altered binding or struct
//! is caught by the same checks that `const` items run at compile time.

use super::*;
use crate::decode::gpu as decode_gpu;
use crate::normals::gpu as normals_gpu;
use crate::triangulate::gpu as triangulate_gpu;

#[path = "../../build/reflect.rs"]
#[allow(dead_code)]
mod reflect;

/// The contract's bindings as `reflect` reads them from `source`.
fn bindings_of(source: &str) -> Vec<Binding> {
    let r = reflect::reflect(source).expect("the shader is valid");
    r.bindings
        .iter()
        .map(|b| Binding {
            name: Box::leak(b.name.clone().into_boxed_str()),
            binding: b.binding,
            kind: match b.kind {
                "Uniform" => BindingKind::Uniform,
                "StorageRead" => BindingKind::StorageRead,
                _ => BindingKind::StorageReadWrite,
            },
        })
        .collect()
}

/// The layout of struct `name` as `reflect` reads it from `source`.
fn struct_of(source: &str, name: &str) -> StructLayout {
    let r = reflect::reflect(source).expect("the shader is valid");
    let s = r
        .structs
        .iter()
        .find(|s| s.name == name)
        .expect("the struct is bound");
    let fields: Vec<(&'static str, u32, u32)> = s
        .members
        .iter()
        .map(|(n, o, z)| (&*Box::leak(n.clone().into_boxed_str()), *o, *z))
        .collect();
    StructLayout {
        name: Box::leak(s.name.clone().into_boxed_str()),
        size: s.size,
        fields: Box::leak(fields.into_boxed_slice()),
    }
}

/// `source` with `from` replaced by `to` (which must occur).
fn altered(source: &str, from: &str, to: &str) -> String {
    assert!(source.contains(from), "'{from}' is in the shader");
    source.replacen(from, to, 1)
}

#[test]
fn the_generated_contract_is_what_the_shaders_declare_and_the_host_agrees() {
    assert_eq!(bindings_of(decode::SOURCE), decode::BINDINGS);
    assert_eq!(bindings_of(triangulate::SOURCE), triangulate::BINDINGS);
    assert_eq!(bindings_of(normals::SOURCE), normals::BINDINGS);
    assert_eq!(struct_of(decode::SOURCE, "Geometry"), decode::GEOMETRY);
    assert_eq!(struct_of(decode::SOURCE, "Plan"), decode::PLAN);
    assert_eq!(
        bindings_mismatch(decode::BINDINGS, &decode_gpu::BINDS),
        None
    );
    assert_eq!(
        bindings_mismatch(triangulate::BINDINGS, &triangulate_gpu::BINDS),
        None
    );
    assert_eq!(
        bindings_mismatch(normals::BINDINGS, &normals_gpu::BINDS),
        None
    );
    let geometry = std::mem::size_of::<decode_gpu::Geometry>();
    assert_eq!(
        struct_mismatch(&decode::GEOMETRY, geometry, decode_gpu::GEOMETRY_FIELDS),
        None
    );
    assert_eq!(decode::WORKGROUP_SIZE, 64);
    assert_eq!(decode::MAX_JUMP, 4);
    assert_eq!(decode::TAU, std::f32::consts::TAU);
}

#[test]
fn a_binding_the_host_does_not_bind_as_declared_is_caught() {
    // A storage buffer made writable in the shader: the host binds it read-only.
    let source = altered(
        decode::SOURCE,
        "var<storage, read> frames",
        "var<storage, read_write> frames",
    );
    assert_eq!(
        bindings_mismatch(&bindings_of(&source), &decode_gpu::BINDS),
        Some("a binding's kind (uniform, storage read, read-write) differs")
    );
    // A binding renamed in the shader: the host binds a name it no longer has.
    let source = altered(
        triangulate::SOURCE,
        "var<storage, read> row_quality",
        "var<storage, read> row_weight",
    );
    let source = source.replace("row_quality[", "row_weight[");
    assert_eq!(
        bindings_mismatch(&bindings_of(&source), &triangulate_gpu::BINDS),
        Some("the host binds a name that the shader does not declare")
    );
    // A binding added to the shader.
    let source = altered(
        normals::SOURCE,
        "@group(0) @binding(2)",
        "@group(0) @binding(3) var<storage, read> extra: array<f32>;\n@group(0) @binding(2)",
    );
    assert_eq!(
        bindings_mismatch(&bindings_of(&source), &normals_gpu::BINDS),
        Some("the shader and the host have different numbers of bindings")
    );
}

#[test]
fn a_struct_laid_out_otherwise_than_the_host_is_caught() {
    let geometry = std::mem::size_of::<decode_gpu::Geometry>();
    // A member added (the size grows).
    let source = altered(
        decode::SOURCE,
        "    _pad: u32,\n}",
        "    _pad: u32,\n    extra: u32,\n}",
    );
    assert_eq!(
        struct_mismatch(
            &struct_of(&source, "Geometry"),
            geometry,
            decode_gpu::GEOMETRY_FIELDS
        ),
        Some("the host struct's size differs from the shader's")
    );
    // Two members swapped (the same size, the offsets differ).
    let source = altered(
        decode::SOURCE,
        "    out_row0: u32,      // first output row, counted from the first row of the tile\n    out_rows: u32, ",
        "    out_rows: u32,\n    out_row0: u32, ",
    );
    assert_eq!(
        struct_mismatch(
            &struct_of(&source, "Geometry"),
            geometry,
            decode_gpu::GEOMETRY_FIELDS
        ),
        Some("a field's offset differs from the shader's")
    );
    // A vec4 member turned into a vec3 and a scalar: the host's field count differs.
    let params = std::mem::size_of::<triangulate_gpu::TriParams>();
    let source = altered(
        triangulate::SOURCE,
        "    rt2: vec4<f32>,",
        "    rt2: vec3<f32>,\n    rt2_w: f32,",
    );
    let source = source
        .replace("tp.rt2.xyz", "tp.rt2")
        .replace("tp.rt2.w", "tp.rt2_w");
    assert_eq!(
        struct_mismatch(
            &struct_of(&source, "TriParams"),
            params,
            triangulate_gpu::TRIPARAMS_FIELDS
        ),
        Some("the host struct has a different number of fields")
    );
}
