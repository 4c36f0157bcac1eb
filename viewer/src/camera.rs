//! The orbit camera: a target point, a distance, an azimuth about the arch's z axis and an
//! elevation above its xy plane (the occlusal plane of arch3d's `arch` frame). Its matrices are
//! the ones the shader applies; [`OrbitCamera::project`] is their CPU mirror, against which the
//! renderer's output is tested.

use nalgebra::{Matrix4, Point3, Vector3};

/// The standard dental views.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// From above the crowns, looking down the arch's −z.
    Occlusal,
    /// From in front of the incisors (the arch's −y side), level with the occlusal plane.
    Buccal,
    /// From behind the molars (the arch's +y side), looking forwards at the teeth's inner faces.
    Lingual,
}

impl Preset {
    /// Every preset with its label.
    pub const ALL: [(Preset, &'static str); 3] = [
        (Preset::Occlusal, "Occlusal"),
        (Preset::Buccal, "Buccal"),
        (Preset::Lingual, "Lingual"),
    ];

    /// (azimuth, elevation) in radians.
    fn angles(self) -> (f32, f32) {
        use std::f32::consts::FRAC_PI_2;
        match self {
            // Straight down would make "up" undefined: a hair off the pole.
            Preset::Occlusal => (-FRAC_PI_2, FRAC_PI_2 - 1e-3),
            Preset::Buccal => (-FRAC_PI_2, 0.15),
            Preset::Lingual => (FRAC_PI_2, 0.35),
        }
    }
}

/// Vertical field of view, radians.
const FOV_Y: f32 = 0.5;

/// An orbit camera (lengths in the model's unit, angles in radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// The point orbited and looked at.
    pub target: Point3<f32>,
    /// Distance from the target.
    pub distance: f32,
    /// Angle about +z from +x to the eye's direction.
    pub azimuth: f32,
    /// Angle of the eye above the xy plane.
    pub elevation: f32,
    /// Radius of the model's bounding sphere (sets the clip planes).
    pub radius: f32,
}

impl OrbitCamera {
    /// The camera that shows the box `lo`..`hi` whole from `preset`.
    pub fn fit(lo: [f32; 3], hi: [f32; 3], preset: Preset) -> Self {
        let centre = Point3::new(
            0.5 * (lo[0] + hi[0]),
            0.5 * (lo[1] + hi[1]),
            0.5 * (lo[2] + hi[2]),
        );
        let radius = 0.5
            * Vector3::new(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])
                .norm()
                .max(1e-3);
        let (azimuth, elevation) = preset.angles();
        Self {
            target: centre,
            distance: radius / (0.5 * FOV_Y).sin() * 1.05,
            azimuth,
            elevation,
            radius,
        }
    }

    /// The eye's position.
    pub fn eye(&self) -> Point3<f32> {
        let (se, ce) = self.elevation.sin_cos();
        let (sa, ca) = self.azimuth.sin_cos();
        self.target + Vector3::new(ce * ca, ce * sa, se) * self.distance
    }

    /// Turns the view by a drag: `dx`, `dy` in radians of azimuth and elevation.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        use std::f32::consts::FRAC_PI_2;
        self.azimuth -= dx;
        self.elevation = (self.elevation + dy).clamp(-FRAC_PI_2 + 1e-3, FRAC_PI_2 - 1e-3);
    }

    /// Moves the target across the view by a drag of `dx`, `dy` (fractions of the view height).
    pub fn pan(&mut self, dx: f32, dy: f32) {
        let (right, up) = self.axes();
        let scale = 2.0 * self.distance * (0.5 * FOV_Y).tan();
        self.target += (-right * dx + up * dy) * scale;
    }

    /// Zooms by `factor` (> 1 comes closer).
    pub fn zoom(&mut self, factor: f32) {
        self.distance =
            (self.distance / factor.max(1e-3)).clamp(1e-3 * self.radius, 1e3 * self.radius);
    }

    /// The view's right and up directions in the model frame.
    fn axes(&self) -> (Vector3<f32>, Vector3<f32>) {
        let forward = (self.target - self.eye()).normalize();
        let right = forward.cross(&Vector3::z()).normalize();
        (right, right.cross(&forward))
    }

    /// Model → clip matrix for a view `aspect` wide per unit of height (wgpu's depth 0..1).
    pub fn view_projection(&self, aspect: f32) -> Matrix4<f32> {
        let (_, up) = self.axes();
        let view = Matrix4::look_at_rh(&self.eye(), &self.target, &up);
        let near = (self.distance - 1.5 * self.radius).max(1e-3 * self.distance);
        let far = self.distance + 1.5 * self.radius;
        let f = 1.0 / (0.5 * FOV_Y).tan();
        #[rustfmt::skip]
        let projection = Matrix4::new(
            f / aspect.max(1e-6), 0.0, 0.0, 0.0,
            0.0, f, 0.0, 0.0,
            0.0, 0.0, far / (near - far), near * far / (near - far),
            0.0, 0.0, -1.0, 0.0,
        );
        projection * view
    }

    /// Where `p` lands in a `width` × `height` image: framebuffer pixel coordinates (x right,
    /// y down, pixel k spans k..k+1) and depth 0..1; `None` outside the clip volume.
    pub fn project(&self, p: &Point3<f32>, width: u32, height: u32) -> Option<[f32; 3]> {
        let clip = self.view_projection(width as f32 / height as f32) * p.to_homogeneous();
        if clip.w <= 0.0 {
            return None;
        }
        let ndc = clip.xyz() / clip.w;
        if ndc.x.abs() > 1.0 || ndc.y.abs() > 1.0 || !(0.0..=1.0).contains(&ndc.z) {
            return None;
        }
        Some([
            (ndc.x + 1.0) * 0.5 * width as f32,
            (1.0 - ndc.y) * 0.5 * height as f32,
            ndc.z,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fitted camera sees every corner of the box, centred, from the preset's side.
    #[test]
    fn a_fitted_box_is_in_view_from_each_preset() {
        let (lo, hi) = ([-30.0, -10.0, -5.0], [30.0, 40.0, 12.0]);
        for (preset, _) in Preset::ALL {
            let cam = OrbitCamera::fit(lo, hi, preset);
            for k in 0..8 {
                let c = Point3::new(
                    if k & 1 == 0 { lo[0] } else { hi[0] },
                    if k & 2 == 0 { lo[1] } else { hi[1] },
                    if k & 4 == 0 { lo[2] } else { hi[2] },
                );
                assert!(cam.project(&c, 800, 600).is_some(), "{preset:?} {c:?}");
            }
            let centre = cam.project(&cam.target, 800, 600).expect("target");
            assert!((centre[0] - 400.0).abs() < 1e-2 && (centre[1] - 300.0).abs() < 1e-2);
        }
        let top = OrbitCamera::fit(lo, hi, Preset::Occlusal);
        assert!(top.eye().z > hi[2]);
        assert!(OrbitCamera::fit(lo, hi, Preset::Buccal).eye().y < lo[1]);
        assert!(OrbitCamera::fit(lo, hi, Preset::Lingual).eye().y > hi[1]);
    }

    /// Orbiting keeps the distance; panning moves the target in the view plane; zoom scales.
    #[test]
    fn orbit_pan_and_zoom() {
        let mut cam = OrbitCamera::fit([-1.0; 3], [1.0; 3], Preset::Buccal);
        let d = (cam.eye() - cam.target).norm();
        cam.orbit(0.3, 0.2);
        assert!(((cam.eye() - cam.target).norm() - d).abs() < 1e-4);
        let before = cam.target;
        cam.pan(0.1, 0.0);
        let forward = (cam.target - cam.eye()).normalize();
        assert!((cam.target - before).dot(&forward).abs() < 1e-5);
        assert!((cam.target - before).norm() > 0.0);
        cam.zoom(2.0);
        assert!((cam.distance - d / 2.0).abs() < 1e-4);
    }
}
