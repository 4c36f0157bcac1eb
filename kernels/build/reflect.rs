//! What a WGSL shader offers its host, read with naga: entry points and their workgroup sizes,
//! resource bindings, the layouts of the structs bound as uniforms, and the named scalar
//! constants. `build.rs` renders it into Rust (`OUT_DIR/contract.rs`, the crate's `contract`
//! module); the contract tests reflect deliberately altered shaders with the same code.

use std::fmt::Write as _;

/// A binding as the shader declares it.
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectedBinding {
    /// The variable's name.
    pub name: String,
    /// `@group`.
    pub group: u32,
    /// `@binding`.
    pub binding: u32,
    /// `Uniform`, `StorageRead` or `StorageReadWrite` (the contract's `BindingKind`).
    pub kind: &'static str,
    /// The uniform's struct type name, when it is one.
    pub struct_name: Option<String>,
}

/// A struct's layout as WGSL lays it out: size and each member's (name, offset, size) in bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectedStruct {
    /// The struct's name.
    pub name: String,
    /// Size in bytes, padding included.
    pub size: u32,
    /// Members in declaration order: (name, offset, size).
    pub members: Vec<(String, u32, u32)>,
}

/// Everything the host must agree with.
#[derive(Debug, Clone, PartialEq)]
pub struct Reflected {
    /// Entry points and their workgroup sizes.
    pub entry_points: Vec<(String, [u32; 3])>,
    /// Every bound resource, by group then binding.
    pub bindings: Vec<ReflectedBinding>,
    /// The structs bound as uniforms.
    pub structs: Vec<ReflectedStruct>,
    /// Named scalar constants as Rust (type, literal).
    pub constants: Vec<(String, &'static str, String)>,
}

/// Parses and validates `source` (with the capabilities the engine requests: none beyond the
/// WebGPU baseline) and reads its contract.
pub fn reflect(source: &str) -> Result<Reflected, String> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| e.emit_to_string(source))?;
    let mut validator = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    );
    validator
        .validate(&module)
        .map_err(|e| e.emit_to_string(source))?;
    let gctx = module.to_ctx();
    let mut bindings = Vec::new();
    let mut structs: Vec<ReflectedStruct> = Vec::new();
    for (_, var) in module.global_variables.iter() {
        let Some(rb) = &var.binding else { continue };
        let name = var.name.clone().ok_or("a bound variable without a name")?;
        let kind = match var.space {
            naga::AddressSpace::Uniform => "Uniform",
            naga::AddressSpace::Storage { access } => {
                if access.contains(naga::StorageAccess::STORE) {
                    "StorageReadWrite"
                } else {
                    "StorageRead"
                }
            }
            other => {
                return Err(format!(
                    "binding '{name}': address space {other:?} is not used by the host"
                ))
            }
        };
        let ty = &module.types[var.ty];
        let mut struct_name = None;
        if let naga::TypeInner::Struct { members, span } = &ty.inner {
            let sname = ty.name.clone().ok_or("a uniform of an unnamed struct")?;
            if !structs.iter().any(|s| s.name == sname) {
                let members = members
                    .iter()
                    .map(|m| {
                        let size = module.types[m.ty].inner.size(gctx);
                        (m.name.clone().unwrap_or_default(), m.offset, size)
                    })
                    .collect();
                structs.push(ReflectedStruct {
                    name: sname.clone(),
                    size: *span,
                    members,
                });
            }
            struct_name = Some(sname);
        }
        bindings.push(ReflectedBinding {
            name,
            group: rb.group,
            binding: rb.binding,
            kind,
            struct_name,
        });
    }
    bindings.sort_by_key(|b| (b.group, b.binding));
    let mut constants = Vec::new();
    for (_, c) in module.constants.iter() {
        let Some(name) = &c.name else { continue };
        let (ty, value) = match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => ("u32", format!("{v}")),
            naga::Expression::Literal(naga::Literal::I32(v)) => ("i32", format!("{v}")),
            // `{:?}` prints the shortest decimal that reads back as the same f32.
            naga::Expression::Literal(naga::Literal::F32(v)) => ("f32", format!("{v:?}")),
            naga::Expression::Literal(naga::Literal::Bool(v)) => ("bool", format!("{v}")),
            _ => continue,
        };
        constants.push((name.clone(), ty, value));
    }
    let entry_points = module
        .entry_points
        .iter()
        .map(|e| (e.name.clone(), e.workgroup_size))
        .collect();
    Ok(Reflected {
        entry_points,
        bindings,
        structs,
        constants,
    })
}

/// The contract of shader `name` (its file stem) as a Rust module of the crate's `contract`
/// module; `path` is the shader's absolute path, included as its source.
pub fn render(name: &str, path: &str, r: &Reflected) -> Result<String, String> {
    let mut s = String::new();
    let sizes: Vec<[u32; 3]> = r.entry_points.iter().map(|e| e.1).collect();
    let Some(size) = sizes.first() else {
        return Err(format!("{name}.wgsl has no entry point"));
    };
    if sizes.iter().any(|s| s != size) || size[1] != 1 || size[2] != 1 {
        return Err(format!(
            "{name}.wgsl: the host dispatches one-dimensional workgroups of one size; entry points have {sizes:?}"
        ));
    }
    if let Some(b) = r.bindings.iter().find(|b| b.group != 0) {
        return Err(format!(
            "{name}.wgsl: binding '{}' is in group {}; the host binds group 0 only",
            b.name, b.group
        ));
    }
    let _ = writeln!(
        s,
        "/// The contract of `shaders/{name}.wgsl`, read by `build.rs`."
    );
    let _ = writeln!(s, "#[allow(dead_code, non_upper_case_globals)]");
    let _ = writeln!(s, "pub mod {name} {{");
    let _ = writeln!(s, "    use super::{{Binding, BindingKind, StructLayout}};");
    let _ = writeln!(s, "    /// The shader's source.");
    let _ = writeln!(s, "    pub const SOURCE: &str = include_str!({path:?});");
    let _ = writeln!(s, "    /// The workgroup size (x) of every entry point.");
    let _ = writeln!(s, "    pub const WORKGROUP_SIZE: u32 = {};", size[0]);
    let _ = writeln!(s, "    /// The entry points.");
    let names: Vec<String> = r
        .entry_points
        .iter()
        .map(|e| format!("{:?}", e.0))
        .collect();
    let _ = writeln!(
        s,
        "    pub const ENTRY_POINTS: &[&str] = &[{}];",
        names.join(", ")
    );
    let _ = writeln!(s, "    /// Every binding (group 0), by binding number.");
    let _ = writeln!(s, "    pub const BINDINGS: &[Binding] = &[");
    for b in &r.bindings {
        let _ = writeln!(
            s,
            "        Binding {{ name: {:?}, binding: {}, kind: BindingKind::{} }},",
            b.name, b.binding, b.kind
        );
    }
    let _ = writeln!(s, "    ];");
    for st in &r.structs {
        let _ = writeln!(s, "    /// The layout of `struct {}`.", st.name);
        let _ = writeln!(
            s,
            "    pub const {}: StructLayout = StructLayout {{",
            st.name.to_uppercase()
        );
        let _ = writeln!(s, "        name: {:?},", st.name);
        let _ = writeln!(s, "        size: {},", st.size);
        let fields: Vec<String> = st
            .members
            .iter()
            .map(|(n, o, z)| format!("({n:?}, {o}, {z})"))
            .collect();
        let _ = writeln!(s, "        fields: &[{}],", fields.join(", "));
        let _ = writeln!(s, "    }};");
    }
    for (n, ty, v) in &r.constants {
        // A shader that names its workgroup size: the same number, emitted once above.
        if n == "WORKGROUP_SIZE" {
            if *v != size[0].to_string() {
                return Err(format!(
                    "{name}.wgsl: const WORKGROUP_SIZE = {v} but @workgroup_size({})",
                    size[0]
                ));
            }
            continue;
        }
        let _ = writeln!(s, "    /// `const {n}` of the shader.");
        let _ = writeln!(s, "    pub const {n}: {ty} = {v};");
    }
    let _ = writeln!(s, "}}");
    Ok(s)
}
