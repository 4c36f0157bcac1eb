//! The knobs of the image formation model, each documented with its unit and default, and the
//! optics of each surface material. Every effect can be switched off; `Effects::ideal()` has
//! them all off.

use serde::{Deserialize, Serialize};

use super::arch::Material;

/// Strength of every effect of the image formation model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Effects {
    /// Camera rays per pixel along each axis (pixel integration); 1 = the pixel centre only.
    pub supersampling: u32,
    /// Scale of the rig's lens distortion coefficients (camera and projector): 0 = none.
    pub lens_distortion: f64,
    /// Projector defocus at its focus distance: σ of the Gaussian blur, projector pixels.
    pub projector_blur_px: f64,
    /// Growth of the projector blur σ per mm away from the focus distance.
    pub projector_blur_px_per_mm: f64,
    /// Camera defocus at its focus distance: σ, camera pixels.
    pub camera_blur_px: f64,
    /// Growth of the camera blur σ per mm away from the focus distance.
    pub camera_blur_px_per_mm: f64,
    /// Radiometric response: digital value ∝ (signal / full well)^(1 / gamma); 1 = linear.
    pub gamma: f64,
    /// Ambient light on the scene, as a fraction of the projector's white at focus.
    pub ambient: f64,
    /// Projector black level as a fraction of its white (1 / contrast ratio).
    pub projector_black: f64,
    /// Exposure: electrons collected from a white Lambertian patch facing the projector at the
    /// focus distance under full white, as a fraction of the full well (doubling it doubles
    /// every signal below saturation).
    pub exposure: f64,
    /// Full-well capacity, electrons (saturation).
    pub full_well_e: f64,
    /// Photon shot noise on (Poisson, drawn as its Gaussian limit: variance = mean electrons).
    pub shot_noise: bool,
    /// Read noise, electrons RMS (Gaussian).
    pub read_noise_e: f64,
    /// Bits per sample of the captured frames: 8, 10, 12 or 16.
    pub bits: u32,
    /// Vignetting: relative loss of light at the image corner (0 = none; the fall-off grows
    /// with the squared distance from the image centre).
    pub vignetting: f64,
    /// Scale of the materials' specular reflectance (0 = matte everywhere).
    pub specular: f64,
    /// Scale of the materials' subsurface scattering radius (0 = opaque surfaces).
    pub subsurface: f64,
}

impl Default for Effects {
    fn default() -> Self {
        Self {
            supersampling: 2,
            lens_distortion: 1.0,
            projector_blur_px: 0.6,
            projector_blur_px_per_mm: 0.08,
            camera_blur_px: 0.5,
            camera_blur_px_per_mm: 0.06,
            gamma: 1.5,
            ambient: 0.05,
            projector_black: 0.002,
            exposure: 0.7,
            full_well_e: 10_000.0,
            shot_noise: true,
            read_noise_e: 5.0,
            bits: 10,
            vignetting: 0.3,
            specular: 1.0,
            subsurface: 1.0,
        }
    }
}

impl Effects {
    /// Every effect off: no noise, no blur, no distortion, linear 16-bit response, matte and
    /// opaque surfaces, no ambient light, a perfect black.
    pub fn ideal() -> Self {
        Self {
            supersampling: 2,
            lens_distortion: 0.0,
            projector_blur_px: 0.0,
            projector_blur_px_per_mm: 0.0,
            camera_blur_px: 0.0,
            camera_blur_px_per_mm: 0.0,
            gamma: 1.0,
            ambient: 0.0,
            projector_black: 0.0,
            exposure: 0.7,
            full_well_e: 10_000.0,
            shot_noise: false,
            read_noise_e: 0.0,
            bits: 16,
            vignetting: 0.0,
            specular: 0.0,
            subsurface: 0.0,
        }
    }

    /// Checks every knob, naming the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let non_negative = [
            ("lens_distortion", self.lens_distortion),
            ("projector_blur_px", self.projector_blur_px),
            ("projector_blur_px_per_mm", self.projector_blur_px_per_mm),
            ("camera_blur_px", self.camera_blur_px),
            ("camera_blur_px_per_mm", self.camera_blur_px_per_mm),
            ("ambient", self.ambient),
            ("projector_black", self.projector_black),
            ("read_noise_e", self.read_noise_e),
            ("vignetting", self.vignetting),
            ("specular", self.specular),
            ("subsurface", self.subsurface),
        ];
        for (name, v) in non_negative {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("{name} must be a non-negative number, not {v}"));
            }
        }
        if !(self.gamma > 0.0 && self.gamma.is_finite()) {
            return Err(format!("gamma must be positive, not {}", self.gamma));
        }
        if !(self.exposure > 0.0 && self.exposure.is_finite()) {
            return Err(format!("exposure must be positive, not {}", self.exposure));
        }
        if !(self.full_well_e >= 1.0) {
            return Err(format!(
                "full_well_e must be at least 1, not {}",
                self.full_well_e
            ));
        }
        if !matches!(self.bits, 8 | 10 | 12 | 16) {
            return Err(format!("bits must be 8, 10, 12 or 16, not {}", self.bits));
        }
        if !(1..=8).contains(&self.supersampling) {
            return Err(format!(
                "supersampling must be 1 to 8, not {}",
                self.supersampling
            ));
        }
        if self.vignetting >= 1.0 || self.projector_black >= 1.0 {
            return Err("vignetting and projector_black must be below 1".into());
        }
        Ok(())
    }
}

/// How a material reflects the projector's light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialOptics {
    /// Diffuse (Lambertian) albedo.
    pub albedo: f64,
    /// Specular reflectance of the Blinn–Phong lobe at its peak.
    pub specular: f64,
    /// Blinn–Phong exponent (larger = glossier).
    pub shininess: f64,
    /// Share of the diffuse light that enters the material and re-emerges blurred.
    pub scatter_share: f64,
    /// σ of the subsurface blur, mm.
    pub scatter_mm: f64,
}

impl Material {
    /// The material's optics (values chosen to resemble published enamel and gingiva
    /// reflectance: enamel bright and glossy with a sub-0.2 mm scattering radius, gingiva
    /// darker and matte).
    pub fn optics(self) -> MaterialOptics {
        match self {
            Material::Enamel => MaterialOptics {
                albedo: 0.75,
                specular: 0.25,
                shininess: 60.0,
                scatter_share: 0.4,
                scatter_mm: 0.12,
            },
            Material::Gingiva => MaterialOptics {
                albedo: 0.45,
                specular: 0.04,
                shininess: 12.0,
                scatter_share: 0.5,
                scatter_mm: 0.12,
            },
            Material::Base => MaterialOptics {
                albedo: 0.8,
                specular: 0.0,
                shininess: 1.0,
                scatter_share: 0.0,
                scatter_mm: 0.0,
            },
        }
    }
}
