//! The server's methods: each reads its params field by field, calls the engine (or the
//! plugins' simulator) as the CLI does, and answers with small JSON; meshes, clouds and reports
//! go to the files the request names, and the answer gives their paths.

use std::path::{Path, PathBuf};
use std::time::Instant;

use arch3d_engine::capture::{shared_root, CaptureManifest};
use arch3d_engine::io::{Model, ScanMetadata, VertexColours};
use arch3d_engine::kernels::{Compute, ComputeMode};
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::plan::PlanFile;
use arch3d_engine::reconstruct::{self, CaptureStep, Reconstructor};
use arch3d_engine::report::trueness::Reference;
use arch3d_engine::rpc::{engine_error, RpcError};
use arch3d_engine::scan::{self, Cancel, PipelineOptions, PipelineProgress, RecordedPlacer};
use arch3d_engine::{formats, fsutil, ply};
use serde_json::{json, Value};

use super::params::Params;
use super::Reporter;

/// Every method a host may call (besides `shutdown`, answered by the server itself).
pub(crate) const METHODS: &[&str] = &[
    "initialize",
    "capture.open",
    "scan.run",
    "reconstruct",
    "register",
    "fuse",
    "mesh.export",
    "trueness",
    "plan.check",
    "guide.run",
    "shutdown",
];

/// What the server keeps between requests.
pub(crate) struct Session {
    /// The compute path `initialize` asked for; each request opens it (a GPU device is not
    /// shared between requests, so one that fails leaves the next a fresh one).
    pub mode: ComputeMode,
}

impl Session {
    fn compute(&self) -> Result<Compute, RpcError> {
        Compute::select(self.mode).map_err(|e| engine(e.into()))
    }
}

type Answer = Result<Value, RpcError>;

fn engine(e: arch3d_engine::Error) -> RpcError {
    engine_error(&e)
}

fn path_str(p: &Path) -> String {
    p.display().to_string()
}

/// `initialize`'s params read and its compute path chosen (on the reader's thread: before it
/// no other request is served).
pub(crate) fn initialize(params: Value) -> Result<(Session, Value), RpcError> {
    let mut p = Params::of(params)?;
    let _client = p.opt_value("client_name");
    let mode = p.opt_choice("compute", &["auto", "cpu", "gpu"])?;
    p.done()?;
    let mode: ComputeMode = match mode {
        Some(m) => m
            .parse()
            .map_err(|e: arch3d_engine::kernels::Error| RpcError::invalid_params("compute", e))?,
        None => ComputeMode::from_env().map_err(|e| engine(e.into()))?,
    };
    let compute = Compute::select(mode).map_err(|e| engine(e.into()))?;
    let described = compute.describe();
    let answer = json!({
        "server": {"name": "arch3d", "version": env!("CARGO_PKG_VERSION")},
        "protocol_version": super::PROTOCOL_VERSION,
        "capabilities": {
            "methods": METHODS,
            "progress": "$/progress",
            "cancel": "$/cancelRequest",
            "scanners": ["sim"],
            "mesh_formats": ["ply", "stl"],
        },
        "compute": described,
    });
    Ok((Session { mode }, answer))
}

/// Runs `method` with `params`.
pub(crate) fn call(
    session: &Session,
    method: &str,
    params: Value,
    (progress, cancel): (&mut Reporter, &Cancel),
) -> Answer {
    let p = Params::of(params)?;
    match method {
        "capture.open" => capture_open(p),
        "scan.run" => scan_run(session, p, progress, cancel),
        "reconstruct" => reconstruct(session, p, progress, cancel),
        "register" => register(session, p, progress, cancel),
        "fuse" => fuse(session, p, progress, cancel),
        "mesh.export" => mesh_export(p),
        "trueness" => trueness(p),
        "plan.check" => plan_check(p),
        "guide.run" => guide_run(session, p, progress),
        _ => Err(RpcError::new(
            arch3d_engine::rpc::codes::METHOD_NOT_FOUND,
            format!("no method `{method}`"),
        )),
    }
}

fn capture_open(mut p: Params) -> Answer {
    let path = p.path("capture")?;
    p.done()?;
    let m = CaptureManifest::load(&path, &shared_root()).map_err(engine)?;
    let pose = m.view_pose.as_ref().map(|v| {
        json!({
            "stage_steps": v.stage_steps,
            "T_arch_scanner": v.t_arch_scanner.as_ref().map(formats::PoseJson::of),
        })
    });
    Ok(json!({
        "capture": path_str(&m.path),
        "codec": m.codec.name(),
        "projector": {"width": m.projector_size.0, "height": m.projector_size.1},
        "bit_depth": m.bit_depth,
        "cameras": m.cameras.iter().map(|c| json!({
            "name": c.name,
            "frames": c.files.len(),
            "first_frame": c.files.first().map(|f| path_str(f)),
        })).collect::<Vec<_>>(),
        "view_pose": pose,
    }))
}

fn scan_run(session: &Session, mut p: Params, progress: &mut Reporter, cancel: &Cancel) -> Answer {
    use arch3d_engine::device::CaptureProgress;
    use arch3d_plugins::sim::arch::Jaw;
    use arch3d_plugins::sim::live::{scan_to_mesh, LiveProgress, LiveScan};
    use arch3d_plugins::sim::rig::Preset;
    use arch3d_plugins::sim::scan::{SimProgress, SimScanConfig};

    p.opt_choice("plugin", &["sim"])?
        .ok_or_else(|| RpcError::invalid_params("plugin", "missing (the scanners known: sim)"))?;
    let jaw = match p.opt_choice("arch", &["lower", "upper"])?.as_deref() {
        Some("upper") => Jaw::Upper,
        _ => Jaw::Lower,
    };
    let views = p.opt_u64("views", 2..=32)?.unwrap_or(10) as usize;
    let seed = p.opt_u64("seed", 0..=u64::MAX)?.unwrap_or(1);
    let preset = match p
        .opt_choice("preset", &["modern", "arch3d-paper"])?
        .as_deref()
    {
        Some("arch3d-paper") => Preset::Arch3dPaper,
        _ => Preset::Modern,
    };
    let voxel_um = p.opt_f64("voxel_um", 10.0..=1000.0)?;
    let output = p.path("output")?;
    p.done()?;
    let folder =
        fsutil::JobFolder::new(&output).map_err(|e| RpcError::invalid_params("output", e))?;
    let mut live = LiveScan {
        config: SimScanConfig {
            preset,
            ..SimScanConfig::new(jaw, views, seed)
        },
        output: output.clone(),
        stage: None,
        pipeline: PipelineOptions {
            threads: super::threads(),
            ..Default::default()
        },
    };
    if let Some(v) = voxel_um {
        live.pipeline.fuse.voxel_um = v;
    }
    let mut at_view = 0;
    let result = scan_to_mesh(
        &live,
        session.compute()?,
        &mut |step| match step {
            LiveProgress::StageTarget { done, of } => {
                progress.report("calibrating the stage", Some(0.1 * done as f64 / of as f64))
            }
            LiveProgress::StageSolve => progress.report("solving the stage", Some(0.1)),
            LiveProgress::Capture(SimProgress::Capture(CaptureProgress::Moving {
                view, ..
            })) => {
                at_view = view;
                progress.report(
                    &format!("capturing view {} of {views}", view + 1),
                    Some(0.1 + 0.4 * view as f64 / views as f64),
                )
            }
            LiveProgress::Capture(SimProgress::Capture(CaptureProgress::Frame {
                frame,
                frames,
            })) => progress.report(
                &format!(
                    "capturing view {} of {views}, frame {frame} of {frames}",
                    at_view + 1
                ),
                Some(
                    0.1 + 0.4 * (at_view as f64 + f64::from(frame) / f64::from(frames))
                        / views as f64,
                ),
            ),
            LiveProgress::Capture(SimProgress::Scene) => {
                progress.report("building the arch", Some(0.1))
            }
            LiveProgress::Pipeline(p) => pipeline_progress(progress, p, 0.5),
        },
        cancel,
    );
    let out = match result {
        Ok(out) => out,
        Err(e) => {
            folder.discard();
            return Err(engine(e));
        }
    };
    let r = &out.result;
    Ok(json!({
        "folder": path_str(&output),
        "meshes": out.meshes.iter().map(|m| path_str(m)).collect::<Vec<_>>(),
        "record": path_str(&output.join(scan::SCAN_RECORD_FILE)),
        "views": r.placed.views.len(),
        "vertices": r.surface.mesh.vertices.len(),
        "triangles": r.surface.mesh.triangles.len(),
        "registration": registration_summary(r),
        "seconds": {"reconstruct": r.seconds.reconstruct, "register": r.seconds.register, "fuse": r.seconds.fuse},
    }))
}

/// The pipeline's progress as a share of the job from `start` to 1.
fn pipeline_progress(progress: &mut Reporter, p: PipelineProgress<'_>, start: f64) {
    let span = 1.0 - start;
    match p {
        PipelineProgress::Views(scan::Progress::Views { done, of, .. }) => progress.report(
            &format!("reconstructed view {done} of {of}"),
            Some(start + 0.3 * span * done as f64 / of as f64),
        ),
        PipelineProgress::Registration(arch3d_engine::register::GraphProgress::Pairs {
            done,
            of,
        }) => progress.report(
            &format!("registered pair {done} of {of}"),
            Some(start + span * (0.3 + 0.3 * done as f64 / of.max(1) as f64)),
        ),
        PipelineProgress::Registration(_) => {
            progress.report("refining every view", Some(start + 0.6 * span))
        }
        PipelineProgress::Fusion(_) => progress.report("fusing", Some(start + 0.7 * span)),
    }
}

fn registration_summary(r: &scan::PipelineResult) -> Value {
    match &r.registration {
        None => Value::Null,
        Some(reg) => json!({
            "pairs_tried": reg.edges.len(),
            "pairs_kept": reg.edges.iter().filter(|e| e.rejected.is_none()).count(),
            "rms_mm": reg.rms_mm,
        }),
    }
}

fn reconstruct(
    session: &Session,
    mut p: Params,
    progress: &mut Reporter,
    cancel: &Cancel,
) -> Answer {
    let capture = p.path("capture")?;
    let rig_path = p.path("rig")?;
    let output = p.path("output")?;
    let place = p.opt_bool("place")?.unwrap_or(false);
    p.done()?;
    fsutil::check_writable([output.as_path()]).map_err(engine)?;
    let inputs = reconstruct::load_capture_inputs(&capture, &rig_path, None).map_err(engine)?;
    let rec = Reconstructor::new(session.compute()?)
        .map_err(engine)?
        .with_filters(&inputs.manifest.filters);
    let placement = if place {
        let t = inputs
            .manifest
            .view_pose
            .as_ref()
            .and_then(|v| v.t_arch_scanner);
        Some(t.ok_or_else(|| {
            engine(arch3d_engine::Error::invalid(
                &capture,
                "view_pose.T_arch_scanner",
                "place needs the view's pose in the manifest",
            ))
        })?)
    } else {
        None
    };
    let names: Vec<String> = inputs
        .manifest
        .cameras
        .iter()
        .map(|c| c.name.clone())
        .collect();
    let mut cloud = reconstruct::reconstruct_capture(
        &rec,
        (&inputs, &rig_path),
        super::threads(),
        (
            &mut |step| match step {
                CaptureStep::Loading { camera, of } => progress.report(
                    &format!("{}: loading frames", names[camera]),
                    Some(camera as f64 / of as f64),
                ),
                CaptureStep::Decoding { camera, of } => progress.report(
                    &format!("{}: decoding and triangulating", names[camera]),
                    Some((camera as f64 + 0.5) / of as f64),
                ),
            },
            cancel,
        ),
    )
    .map_err(engine)?;
    let t = Instant::now();
    if let Some(t_arch_scanner) = &placement {
        reconstruct::transform_points(&mut cloud.points, t_arch_scanner);
    }
    let comment = format!(
        "arch3d serve reconstruct {}\nunits {} in the {} frame",
        capture.display(),
        inputs.rig.length_unit,
        if placement.is_some() {
            "arch"
        } else {
            "scanner"
        }
    );
    ply::write_cloud(
        &output,
        &cloud.points,
        inputs.manifest.cameras.len() > 1,
        &comment,
    )
    .map_err(engine)?;
    Ok(json!({
        "output": path_str(&output),
        "points": cloud.points.len(),
        "cameras": names.iter().zip(&cloud.counts).map(|(n, c)| json!({"name": n, "points": c.points})).collect::<Vec<_>>(),
        "seconds": {
            "load": cloud.load_s,
            "decode": cloud.times.decode_s,
            "triangulate": cloud.times.triangulate_s,
            "normals": cloud.times.normals_s,
            "write": t.elapsed().as_secs_f64(),
        },
        "compute": rec.compute().describe(),
    }))
}

fn register(session: &Session, mut p: Params, progress: &mut Reporter, cancel: &Cancel) -> Answer {
    use arch3d_engine::register::{register_clouds, IcpOptions, IcpProgress, Units};
    let source = p.path("source")?;
    let target = p.path("target")?;
    let init = p.opt_path("init")?;
    let output = p.opt_path("output")?;
    let units = match p.opt_choice("units", &["mm", "m"])?.as_deref() {
        Some("m") => Units::Metres,
        _ => Units::Millimetres,
    };
    let mut options = IcpOptions::default();
    if let Some(schedule) = p.opt_positive_list("schedule_mm")? {
        options.schedule_mm = schedule;
    }
    p.done()?;
    if let Some(o) = &output {
        fsutil::check_writable([o.as_path()]).map_err(engine)?;
    }
    let file = register_clouds(
        &session.compute()?,
        (&source, &target),
        init.as_deref(),
        units,
        &options,
        (
            &mut |step: IcpProgress| progress.report(&format!("{step:?}"), None),
            cancel,
        ),
    )
    .map_err(engine)?;
    if let Some(o) = &output {
        formats::write(o, &file).map_err(engine)?;
    }
    serde_json::to_value(&file)
        .map_err(|e| RpcError::new(arch3d_engine::rpc::codes::INTERNAL_ERROR, e.to_string()))
}

fn fuse(session: &Session, mut p: Params, progress: &mut Reporter, cancel: &Cancel) -> Answer {
    let views = p.paths("views")?;
    let rig_path = p.path("rig")?;
    let outputs = p.paths("outputs")?;
    let register = p.opt_bool("register")?.unwrap_or(true);
    let voxel_um = p.opt_f64("voxel_um", 10.0..=1000.0)?;
    p.done()?;
    for (i, o) in outputs.iter().enumerate() {
        scan::MeshFormat::of(o)
            .map_err(|e| RpcError::invalid_params(&format!("outputs[{i}]"), e))?;
    }
    fsutil::check_writable(outputs.iter().map(|p| p.as_path())).map_err(engine)?;
    let manifests = scan::view_manifests(&views).map_err(engine)?;
    let rig = arch3d_engine::rig::Rig::load(&rig_path).map_err(engine)?;
    let first = CaptureManifest::load(&manifests[0], &shared_root()).map_err(engine)?;
    let rec = Reconstructor::new(session.compute()?)
        .map_err(engine)?
        .with_filters(&first.filters);
    let mut options = PipelineOptions {
        registration: register.then(Default::default),
        threads: super::threads(),
        ..Default::default()
    };
    if let Some(v) = voxel_um {
        options.fuse.voxel_um = v;
    }
    let result = scan::run_pipeline(
        &rec,
        (&rig, &rig_path),
        &manifests,
        &RecordedPlacer,
        &options,
        (&mut |s| pipeline_progress(progress, s, 0.0), cancel),
    )
    .map_err(engine)?;
    let metadata = ScanMetadata::fused_quality(&manifests, options.fuse.voxel_um);
    for o in &outputs {
        scan::write_mesh(o, &result.surface, &VertexColours::Quality, &metadata).map_err(engine)?;
    }
    Ok(json!({
        "outputs": outputs.iter().map(|o| path_str(o)).collect::<Vec<_>>(),
        "views": result.placed.views.len(),
        "vertices": result.surface.mesh.vertices.len(),
        "triangles": result.surface.mesh.triangles.len(),
        "registration": registration_summary(&result),
        "seconds": {"reconstruct": result.seconds.reconstruct, "register": result.seconds.register, "fuse": result.seconds.fuse},
    }))
}

fn mesh_export(mut p: Params) -> Answer {
    let input = p.path("input")?;
    let output = p.path("output")?;
    let colours = p
        .opt_choice("colours", &["quality", "deviation", "none"])?
        .unwrap_or_else(|| "quality".into());
    let reference = p.opt_path("reference")?;
    let range_um = p.opt_f64("range_um", 1.0..=10_000.0)?.unwrap_or(50.0);
    p.done()?;
    let format = output
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(format.as_deref(), Some("ply" | "stl")) {
        return Err(RpcError::invalid_params(
            "output",
            "a mesh is exported as .ply (with vertex colours) or .stl",
        ));
    }
    if colours == "deviation" && reference.is_none() {
        return Err(RpcError::invalid_params(
            "reference",
            "missing: colours \"deviation\" measures against a reference mesh",
        ));
    }
    fsutil::check_writable([output.as_path()]).map_err(engine)?;
    let model = Model::open(&input).map_err(engine)?;
    if !model.is_mesh() {
        return Err(engine(arch3d_engine::Error::invalid(
            &model.path,
            "faces",
            "none: a cloud, not a mesh",
        )));
    }
    let deviation_mm = match &reference {
        Some(r) => Some(deviations(&model, &TriangleMesh::load(r).map_err(engine)?)),
        None => None,
    };
    let rgb: Vec<[u8; 3]> = match (colours.as_str(), &deviation_mm) {
        ("deviation", Some(d)) => d
            .iter()
            .map(|v| {
                if v.is_finite() {
                    bytes(arch3d_engine::io::deviation_colour(
                        1e3 * v,
                        range_um as f32,
                    ))
                } else {
                    [128, 128, 128]
                }
            })
            .collect(),
        ("quality", _) => match &model.quality {
            Some(q) => q
                .iter()
                .map(|v| bytes(arch3d_engine::io::quality_colour(*v)))
                .collect(),
            None => vec![[200, 200, 200]; model.positions.len()],
        },
        _ => vec![[200, 200, 200]; model.positions.len()],
    };
    if format.as_deref() == Some("stl") {
        let mesh = TriangleMesh {
            vertices: model
                .positions
                .iter()
                .map(|p| nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
                .collect(),
            triangles: model.triangles.clone(),
        };
        mesh.write_stl(&output).map_err(engine)?;
    } else {
        arch3d_engine::io::write_coloured_ply(
            &output,
            &model.positions,
            &model.triangles,
            &rgb,
            &format!(
                "arch3d mesh.export of {}, mm, colours: {colours}{}",
                model.path.display(),
                if colours == "deviation" {
                    format!(" (blue -{range_um} µm, green 0, red +{range_um} µm, grey unmeasured)")
                } else {
                    String::new()
                }
            ),
        )
        .map_err(engine)?;
    }
    let (lo, hi) = model.bounds();
    let deviation = deviation_mm.as_ref().map(|d| {
        let measured: Vec<f64> = d
            .iter()
            .filter(|v| v.is_finite())
            .map(|v| f64::from(*v))
            .collect();
        let n = measured.len().max(1) as f64;
        json!({
            "measured": measured.len(),
            "unmeasured": d.len() - measured.len(),
            "mean_mm": measured.iter().sum::<f64>() / n,
            "rms_mm": (measured.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
            "max_abs_mm": measured.iter().fold(0.0f64, |m, v| m.max(v.abs())),
        })
    });
    Ok(json!({
        "output": path_str(&output),
        "source": path_str(&model.path),
        "vertices": model.positions.len(),
        "triangles": model.triangles.len(),
        "bounds_mm": {"min": lo, "max": hi},
        "colours": colours,
        "range_um": range_um,
        "deviation": deviation,
    }))
}

fn bytes(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// Signed distance of every vertex of `model` to `reference`, mm (NaN where none is near).
fn deviations(model: &Model, reference: &TriangleMesh) -> Vec<f32> {
    let index = Reference::new(reference);
    arch3d_engine::kernels::par::map(&model.positions, super::threads(), |p| {
        let q = nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        index.closest(&q).map_or(f32::NAN, |(d, _, _)| d as f32)
    })
}

fn trueness(mut p: Params) -> Answer {
    use arch3d_engine::report::{trueness, TruenessOptions};
    let input = p.path("input")?;
    let reference = p.path("reference")?;
    let best_fit = p.opt_bool("best_fit")?.unwrap_or(false);
    let output = p.opt_path("output")?;
    p.done()?;
    if let Some(o) = &output {
        fsutil::check_writable([o.as_path()]).map_err(engine)?;
    }
    let model = Model::open(&input).map_err(engine)?;
    let points: Vec<nalgebra::Point3<f64>> = model
        .positions
        .iter()
        .map(|p| nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    let reference_mesh = TriangleMesh::load(&reference).map_err(engine)?;
    let options = TruenessOptions {
        best_fit,
        ..Default::default()
    };
    let file = trueness(&points, &reference_mesh, &options).to_file();
    if let Some(o) = &output {
        formats::write(o, &file).map_err(engine)?;
    }
    serde_json::to_value(&file)
        .map_err(|e| RpcError::new(arch3d_engine::rpc::codes::INTERNAL_ERROR, e.to_string()))
}

fn plan_check(mut p: Params) -> Answer {
    let plan = match p.opt_value("plan") {
        None => return Err(RpcError::invalid_params("plan", "missing")),
        Some(Value::String(path)) => PlanFile::load(&PathBuf::from(path)).map_err(engine)?,
        // A plan the host edited, sent as it is: checked as a file named `params.plan` would be.
        Some(v @ Value::Object(_)) => {
            let at = Path::new("params.plan");
            let plan: PlanFile =
                serde_json::from_value(v).map_err(|e| RpcError::invalid_params("plan", e))?;
            plan.validate(at).map_err(engine)?;
            plan
        }
        Some(_) => {
            return Err(RpcError::invalid_params(
                "plan",
                "expected a plan file's path or an arch3d-plan/1 object",
            ))
        }
    };
    p.done()?;
    let (clearances, violations) = arch3d_engine::plan::check(&plan);
    let row = |c: &arch3d_engine::plan::Clearance| {
        json!({
            "implant": c.implant,
            "fdi": plan.implants[c.implant].fdi,
            "structure": c.structure,
            "clearance_mm": c.clearance_mm,
            "margin_mm": c.margin_mm,
        })
    };
    Ok(json!({
        "ok": violations.is_empty(),
        "clearances": clearances.iter().map(row).collect::<Vec<_>>(),
        "violations": violations.iter().map(row).collect::<Vec<_>>(),
    }))
}

fn guide_run(session: &Session, mut p: Params, progress: &mut Reporter) -> Answer {
    use arch3d_engine::guide::GuideProgress;
    let folder = p.path("scan")?;
    p.done()?;
    let record =
        arch3d_plugins::sim::guide::guide_on_scan(&folder, &session.compute()?, &mut |g| match g {
            GuideProgress::Moving { .. } => progress.report("moving to the planned axis", None),
            GuideProgress::Holding { .. } => progress.report("holding the axis", None),
            GuideProgress::Drilling { to_go_mm, .. } => {
                progress.report(&format!("drilling: {to_go_mm:.2} mm to go"), None)
            }
        })
        .map_err(engine)?;
    serde_json::to_value(&record)
        .map_err(|e| RpcError::new(arch3d_engine::rpc::codes::INTERNAL_ERROR, e.to_string()))
}
