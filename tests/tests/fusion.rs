//! TSDF fusion and meshing on analytic geometry: a sphere seen by cameras around it, its range
//! images ray-cast exactly, fused and meshed; the mesh against the sphere.

use arch3d_engine::camera::PinholeModel;
use arch3d_engine::fuse::{
    extract_surface, fill_holes, remove_islands, volume_spec, FuseOptions, Volume,
};
use arch3d_engine::kernels::tsdf::{integrate, RangeImage};
use arch3d_engine::kernels::Compute;
use arch3d_tests::gpu_or_skip;
use nalgebra::{Isometry3, Point2, Point3, Vector3};

const RADIUS_MM: f64 = 8.0;

fn camera() -> PinholeModel {
    PinholeModel {
        width: 640,
        height: 480,
        fx: 1400.0,
        fy: 1400.0,
        cx: 319.5,
        cy: 239.5,
        dist: [-0.02, 0.01, 0.0, 0.0, 0.0],
    }
}

/// `T_cam_world` of a camera 80 mm from the sphere's centre (the world origin), looking at it
/// from direction `dir`.
fn look_at(dir: Vector3<f64>) -> Isometry3<f64> {
    let eye = Point3::from(dir.normalize() * 80.0);
    let up = if dir.y.abs() > 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    // nalgebra's look_at_rh looks down −z; the camera looks down +z, so flip.
    let view = Isometry3::look_at_rh(&eye, &Point3::origin(), &up);
    Isometry3::rotation(Vector3::new(std::f64::consts::PI, 0.0, 0.0)) * view
}

/// The range image of the sphere seen by `cam` at `t_cam_world`: the point and normal per
/// pixel, weighted by incidence.
fn range_image(cam: &PinholeModel, t_cam_world: &Isometry3<f64>) -> RangeImage {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let centre = t_cam_world * Point3::origin();
    let mut image = RangeImage::empty(cam.width, cam.height);
    for v in 0..h {
        for u in 0..w {
            let n = cam.undistort_pixel(Point2::new(u as f64, v as f64));
            let d = Vector3::new(n.x, n.y, 1.0).normalize();
            // |s d − c|² = R²: s = d·c − sqrt((d·c)² − |c|² + R²).
            let dc = d.dot(&centre.coords);
            let disc = dc * dc - centre.coords.norm_squared() + RADIUS_MM * RADIUS_MM;
            if disc <= 0.0 {
                continue;
            }
            let s = dc - disc.sqrt();
            let p = d * s;
            let normal = (p - centre.coords).normalize();
            let cos = -normal.dot(&d);
            if cos < 0.1 {
                continue;
            }
            image.points[v * w + u] = [p.x as f32, p.y as f32, p.z as f32, cos as f32];
            image.normals[v * w + u] = [
                normal.x as f32,
                normal.y as f32,
                normal.z as f32,
                cos as f32,
            ];
        }
    }
    image.intrinsics = [cam.fx as f32, cam.fy as f32, cam.cx as f32, cam.cy as f32];
    image.distortion = cam.dist.map(|d| d as f32);
    image.t_cam_volume = arch3d_engine::register::rigid34(t_cam_world).0;
    image
}

fn views() -> Vec<(Isometry3<f64>, RangeImage)> {
    let cam = camera();
    [
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(1.0, 0.0, 0.6),
        Vector3::new(-1.0, 0.2, 0.6),
        Vector3::new(0.1, 1.0, 0.5),
    ]
    .iter()
    .map(|d| {
        let t = look_at(*d);
        (t, range_image(&cam, &t))
    })
    .collect()
}

/// Points of the sphere's surface seen by the views (for block allocation).
fn seen_points(views: &[(Isometry3<f64>, RangeImage)]) -> Vec<[f32; 3]> {
    let mut out = Vec::new();
    for (t, im) in views {
        let inv = t.inverse();
        for q in im.points.iter().filter(|q| q[3] > 0.0) {
            let p = inv * Point3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2]));
            out.push([p.x as f32, p.y as f32, p.z as f32]);
        }
    }
    out
}

fn fused(compute: &Compute) -> Volume {
    fused_views(compute, views())
}

fn fused_views(compute: &Compute, views: Vec<(Isometry3<f64>, RangeImage)>) -> Volume {
    let options = FuseOptions::default();
    let spec = volume_spec(&options).unwrap();
    let mut volume = Volume::allocate(
        spec,
        seen_points(&views).into_iter(),
        options.memory_budget_bytes,
    )
    .unwrap();
    let images: Vec<RangeImage> = views.into_iter().map(|(_, im)| im).collect();
    integrate(compute, &spec, &volume.blocks, &images, &mut volume.voxels).unwrap();
    volume
}

#[test]
fn a_fused_sphere_is_one_surface_on_the_sphere() {
    let volume = fused(&Compute::cpu());
    let mut surface = extract_surface(&volume, FuseOptions::default().min_weight);
    let before = surface.mesh.triangles.len();
    let removed = remove_islands(&mut surface, 0.05);
    let errors: Vec<f64> = surface
        .mesh
        .vertices
        .iter()
        .map(|v| v.coords.norm() - RADIUS_MM)
        .collect();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    // The cap the first camera sees head on (within 45°), away from every view's rim.
    let cap: Vec<f64> = surface
        .mesh
        .vertices
        .iter()
        .zip(&errors)
        .filter(|(v, _)| v.coords.normalize().z > 0.7)
        .map(|(_, e)| *e)
        .collect();
    let cap_rms = (cap.iter().map(|e| e * e).sum::<f64>() / cap.len() as f64).sqrt();
    let cap_mean = cap.iter().sum::<f64>() / cap.len() as f64;
    eprintln!(
        "cap: {} vertices, RMS {:.2} µm, mean {:+.2} µm",
        cap.len(),
        1000.0 * cap_rms,
        1000.0 * cap_mean
    );
    let worst = errors.iter().fold(0.0f64, |a, e| a.max(e.abs()));
    eprintln!(
        "{} blocks, {} triangles ({before} before {removed} islands removed); radius error RMS {:.2} µm, worst {:.2} µm",
        volume.blocks.len(),
        surface.mesh.triangles.len(),
        1000.0 * rms,
        1000.0 * worst
    );
    // The islands are slivers at the grazing rim; the sphere is one piece.
    assert!(surface.mesh.triangles.len() as f64 > 0.98 * before as f64);
    let mut one = surface.clone();
    assert_eq!(
        remove_islands(&mut one, 1.0),
        0,
        "more than one large component"
    );
    // Exact range images: what is left is the fusion's own error, which must sit far below a
    // view's 7 µm noise — under a micrometre; at the views' rims, seen at up to 84° (cos 0.1),
    // under 25 µm (half a 57 µm footprint at the steepest slopes the range images keep).
    assert!(rms < 0.001, "RMS {rms} mm");
    assert!(cap_rms < 0.001, "cap RMS {cap_rms} mm");
    assert!(worst < 0.025, "worst {worst} mm");
}

/// The range images of a dark, steep surface are speckled: the decoder refuses a third of
/// the pixels or more. With 40 % of every image's pixels dropped at random and the holes
/// filled, the sphere is meshed as wholly and as truly as from the full images.
#[test]
fn a_sphere_seen_through_speckled_images_is_as_whole_and_as_true() {
    let full = views();
    let speckle = |fill_px: u32| -> Vec<(Isometry3<f64>, RangeImage)> {
        full.iter()
            .enumerate()
            .map(|(i, (t, im))| {
                let mut im = im.clone();
                for k in 0..im.points.len() {
                    // SplitMix64's finaliser of (image, pixel): a fair, repeatable coin.
                    let mut z = ((i as u64) << 32 | k as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
                    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                    if (z ^ (z >> 31)) % 100 < 40 {
                        im.points[k] = [0.0; 4];
                        im.normals[k] = [0.0; 4];
                    }
                }
                fill_holes(&mut im, fill_px, 2);
                (*t, im)
            })
            .collect()
    };
    let (speckled, unfilled) = (speckle(FuseOptions::default().fill_radius_px), speckle(0));
    let mesh = |views| {
        let mut s = extract_surface(&fused_views(&Compute::cpu(), views), 1e-3);
        remove_islands(&mut s, 0.05);
        s
    };
    let shreds = mesh(unfilled).mesh.triangles.len();
    let (whole, holed) = (mesh(full), mesh(speckled));
    let rms = |s: &arch3d_engine::fuse::SurfaceMesh| {
        let e2: f64 = s
            .mesh
            .vertices
            .iter()
            .map(|v| (v.coords.norm() - RADIUS_MM).powi(2))
            .sum();
        (e2 / s.mesh.vertices.len() as f64).sqrt()
    };
    eprintln!(
        "full images: {} triangles, RMS {:.2} µm; 40 % of pixels dropped: {shreds} triangles unfilled, {} filled, RMS {:.2} µm",
        whole.mesh.triangles.len(),
        1e3 * rms(&whole),
        holed.mesh.triangles.len(),
        1e3 * rms(&holed)
    );
    // Without the filling, a voxel whose four pixels are all holes (one in 40 here) sees
    // nothing from that view, and a cell needs its eight corners seen: an eighth of the
    // sphere is lost (12.5 % here). With it, all but the rims, where holes open to one side
    // stay empty, is meshed (3.8 % lost here).
    assert!(
        (shreds as f64) < 0.9 * whole.mesh.triangles.len() as f64,
        "unfilled: {shreds} triangles"
    );
    assert!(
        holed.mesh.triangles.len() as f64 > 0.95 * whole.mesh.triangles.len() as f64,
        "{} of {} triangles",
        holed.mesh.triangles.len(),
        whole.mesh.triangles.len()
    );
    let mut one = holed.clone();
    assert_eq!(remove_islands(&mut one, 1.0), 0, "one piece");
    // Exact images: tangent planes carried a pixel or two are exact on the sphere to
    // (footprint)² / 2R = (0.06 mm)² / 16 mm, a fifth of a micrometre.
    assert!(rms(&holed) < 0.001, "RMS {} mm", rms(&holed));
}

#[test]
fn gpu_fusion_matches_the_mirror() {
    let Some(gpu) = gpu_or_skip("gpu_fusion_matches_the_mirror") else {
        return;
    };
    let (c, g) = (fused(&Compute::cpu()), fused(&gpu));
    let mut worst = 0.0f32;
    let mut differ = 0;
    for (a, b) in c.voxels.iter().zip(&g.voxels) {
        if (a[1] > 0.0) != (b[1] > 0.0) {
            differ += 1;
        }
        worst = worst.max((a[0] - b[0]).abs()).max((a[1] - b[1]).abs());
    }
    eprintln!(
        "{} voxels: {differ} seen by one path only, largest difference {worst:e}",
        c.voxels.len()
    );
    assert!(differ <= c.voxels.len() / 100_000, "{differ}");
    assert!(worst < 1e-3, "{worst}");
}

/// The fused sphere written as GLB (quality colours and a deviation map), binary PLY with
/// normals and STL: both GLBs pass the Khronos glTF validator (run by
/// `scripts/validate_gltf.sh`, which installs it) with no error, and the STL and PLY read back
/// with the mesh's counts.
#[test]
fn the_fused_mesh_files_are_valid() {
    use arch3d_engine::io::{write_glb, write_surface_ply, ScanMetadata, VertexColours};
    use arch3d_engine::mesh::TriangleMesh;
    let volume = fused(&Compute::cpu());
    let mut surface = extract_surface(&volume, FuseOptions::default().min_weight);
    remove_islands(&mut surface, 0.05);
    let dir = tempfile::tempdir().expect("temp dir");
    let meta = |colours: &str| ScanMetadata {
        units: "mm".into(),
        frame: "world".into(),
        captures: vec!["sphere".into()],
        trueness_rms_mm: Some(0.0005),
        voxel_um: 50.0,
        colours: colours.into(),
    };
    let quality = dir.path().join("quality.glb");
    write_glb(
        &quality,
        &surface,
        &VertexColours::Quality,
        &meta("quality"),
    )
    .expect("glb");
    let deviation = dir.path().join("deviation.glb");
    let d: Vec<f32> = surface
        .mesh
        .vertices
        .iter()
        .map(|v| (v.coords.norm() - RADIUS_MM) as f32)
        .collect();
    write_glb(
        &deviation,
        &surface,
        &VertexColours::Deviation {
            deviation_mm: d,
            range_mm: 0.005,
        },
        &meta("deviation"),
    )
    .expect("glb");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/validate_gltf.sh");
    let out = std::process::Command::new("bash")
        .arg(script)
        .arg(&quality)
        .arg(&deviation)
        .output()
        .expect("run the validator");
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "validator: {text}");
    assert_eq!(text.matches(": 0 errors").count(), 2, "{text}");
    let ply = dir.path().join("sphere.ply");
    write_surface_ply(&ply, &surface, "sphere").expect("ply");
    let stl = dir.path().join("sphere.stl");
    surface.mesh.write_stl(&stl).expect("stl");
    for path in [&ply, &stl] {
        let back = TriangleMesh::load(path).expect("read back");
        assert_eq!(
            back.triangles.len(),
            surface.mesh.triangles.len(),
            "{path:?}"
        );
    }
    let back = TriangleMesh::load(&ply).expect("ply");
    assert_eq!(back.vertices.len(), surface.mesh.vertices.len());
}
