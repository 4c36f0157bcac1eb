//! Calibrations exported as OpenCV FileStorage YAML.

use crate::camera::PinholeModel;

/// Writes one camera as OpenCV FileStorage YAML (`image_width`, `image_height`,
/// `camera_matrix`, `distortion_coefficients`), the layout `cv::FileStorage` and OpenCV's
/// calibration sample read.
pub fn camera_yaml(model: &PinholeModel, rms_px: Option<f64>) -> String {
    let mat = |name: &str, rows: usize, cols: usize, data: &[f64]| {
        let values: Vec<String> = data.iter().map(|v| format!("{v:.17e}")).collect();
        format!("{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n", values.join(", "))
    };
    let mut out = format!(
        "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\n",
        model.width, model.height
    );
    if let Some(r) = rms_px {
        out.push_str(&format!("avg_reprojection_error: {r:.17e}\n"));
    }
    out.push_str(&mat(
        "camera_matrix",
        3,
        3,
        &[
            model.fx, 0.0, model.cx, 0.0, model.fy, model.cy, 0.0, 0.0, 1.0,
        ],
    ));
    out.push_str(&mat("distortion_coefficients", 5, 1, &model.dist));
    out
}
