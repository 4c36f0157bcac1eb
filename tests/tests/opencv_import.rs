//! OpenCV FileStorage calibrations from the shared data, in XML and YAML, read through the key
//! layouts into rigs; the numbers are those printed in the files.

use arch3d_engine::opencv::{detect_layout, import_procam, FileStorage, SizeOverrides};
use arch3d_tests::shared;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1.0)
}

#[test]
fn slstudio_xml_becomes_a_rig() {
    let fs = FileStorage::load(&shared(
        "data/structured-light/slstudio-skull/calibration.xml",
    ))
    .unwrap();
    let layout = detect_layout(&fs).unwrap();
    assert_eq!(layout.name, "slstudio");
    let rig = import_procam(&fs, &layout, SizeOverrides::default(), "mm").unwrap();
    let cam = &rig.cameras[0].model;
    assert_eq!((cam.width, cam.height), (1688, 1352));
    assert!(
        close(cam.fx, 2.19512036e+03)
            && close(cam.cx, 843.5)
            && close(cam.dist[0], -5.80352657e-02)
    );
    let proj = &rig.projector.as_ref().unwrap().model;
    assert_eq!((proj.width, proj.height), (1824, 1140));
    assert!(close(proj.cy, 1.10911121e+03));
    let t = rig.t_proj_cam(0).unwrap().translation.vector;
    // Stored as f32 in the file, converted through a quaternion here.
    assert!(
        (t - nalgebra::Vector3::new(-1.45282562e+02, -3.64983406e+01, 6.79231644e+01)).norm()
            < 1e-4,
        "{t}"
    );
}

#[test]
fn procam_xml_needs_the_projector_size_and_keeps_its_pose() {
    let path = shared("data/structured-light/kamino410-procam-capture0/calibration_result.xml");
    let fs = FileStorage::load(&path).unwrap();
    let layout = detect_layout(&fs).unwrap();
    assert_eq!(layout.name, "procam");
    let err = import_procam(&fs, &layout, SizeOverrides::default(), "block")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("calibration_result.xml") && err.contains("projector size"),
        "{err}"
    );
    let rig = import_procam(
        &fs,
        &layout,
        SizeOverrides {
            camera: None,
            projector: Some((1024, 768)),
        },
        "block",
    )
    .unwrap();
    let cam = &rig.cameras[0].model;
    assert_eq!(
        (cam.width, cam.height),
        (1280, 1024),
        "img_shape is [rows, cols]"
    );
    assert!(
        close(cam.dist[4], 3.1254596570907323e+00)
            && close(
                rig.projector.as_ref().unwrap().model.fy,
                3.8932555903450616e+03
            )
    );
    let t = rig.t_proj_cam(0).unwrap().translation.vector;
    assert!(
        (t - nalgebra::Vector3::new(
            8.5737214348908466e+01,
            -6.3045718819563251e+02,
            -1.0084398390544085e+02
        ))
        .norm()
            < 1e-9
    );
}

#[test]
fn opencv_yaml_is_read() {
    let fs = FileStorage::load(&shared(
        "data/calibration/opencv-samples-stereo/intrinsics.yml",
    ))
    .unwrap();
    let (fx, fy, cx, cy) = fs.camera_matrix("M1").unwrap();
    assert!(
        close(fx, 5.3480326845051309e+02)
            && close(fy, fx)
            && close(cx, 3.3568643204394891e+02)
            && close(cy, 2.4066183054066337e+02)
    );
    assert!(close(
        fs.distortion("D2").unwrap()[1],
        -1.1214173641213163e-01
    ));
    let fs = FileStorage::load(&shared(
        "data/calibration/opencv-samples-stereo/left_intrinsics.yml",
    ))
    .unwrap();
    assert_eq!(fs.numbers("image_width", 1).unwrap(), vec![640.0]);
    assert!(close(
        fs.camera_matrix("camera_matrix").unwrap().0,
        5.3591573396163199e+02
    ));
}
