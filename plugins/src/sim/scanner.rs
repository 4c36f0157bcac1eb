//! The simulated scanner: implements the engine's [`Projector`], [`Cameras`] and [`Stage`]
//! traits over a [`Scene`], a virtual rig and a [`SimStage`].

use arch3d_engine::device::{Cameras, Plate, Projector, Stage, StageStatus};
use arch3d_engine::image::GrayImage;
use arch3d_engine::{Error, Result};
use nalgebra::{Isometry3, Point3};

use super::effects::Effects;
use super::optics::{
    camera_geometry, expose, irradiance, projector_planes, CameraGeometry, Casting, PlacedDevice,
    ProjectorPlanes, Scene,
};
use super::rig::RigGeometry;
use super::stage::SimStage;

/// Ground truth of one head pose the scanner imaged from.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseTruth {
    /// True `T_arch_scanner`.
    pub t_arch_scanner: Isometry3<f64>,
    /// Triangles that at least one camera saw lit by the projector.
    pub seen_triangles: Vec<u32>,
    /// Of those, the ones lit within the grazing limit.
    pub measurable_triangles: Vec<u32>,
}

/// The simulated scanner.
pub struct SimScanner<'s> {
    scene: &'s Scene,
    rig: RigGeometry,
    effects: Effects,
    stage: SimStage,
    seed: u64,
    threads: usize,
    casting: Casting,
    cancel: arch3d_engine::scan::Cancel,
    geometry: Option<(Isometry3<f64>, Vec<CameraGeometry>)>,
    planes: Option<ProjectorPlanes>,
    captures: u64,
    poses: Vec<PoseTruth>,
}

impl<'s> SimScanner<'s> {
    /// A scanner imaging `scene` with `rig` (its lens models are the true ones) on `stage`.
    pub fn new(
        scene: &'s Scene,
        rig: RigGeometry,
        effects: Effects,
        stage: SimStage,
        seed: u64,
        threads: usize,
    ) -> Result<Self> {
        effects
            .validate()
            .map_err(|m| Error::Usage(format!("simulator effects: {m}")))?;
        if rig.rig.projector.is_none() || rig.rig.cameras.is_empty() {
            return Err(Error::Usage(
                "the simulated rig needs a projector and a camera".into(),
            ));
        }
        Ok(Self {
            scene,
            rig,
            effects,
            stage,
            seed,
            threads: threads.max(1),
            casting: Casting::default(),
            cancel: arch3d_engine::scan::Cancel::new(),
            geometry: None,
            planes: None,
            captures: 0,
            poses: Vec::new(),
        })
    }

    /// The scanner casting its rays by `casting` (fans unless told).
    pub fn with_casting(mut self, casting: Casting) -> Self {
        self.casting = casting;
        self
    }

    /// The scanner refusing to capture (with [`Error::Cancelled`]) once `cancel` is raised: a
    /// scan stops at the next frame.
    pub fn with_cancel(mut self, cancel: arch3d_engine::scan::Cancel) -> Self {
        self.cancel = cancel;
        self
    }

    /// Every head pose imaged so far, in order, with what it saw.
    pub fn poses(&self) -> &[PoseTruth] {
        &self.poses
    }

    /// The camera geometry at the current stage pose (cast when the pose changed).
    pub fn geometry(&mut self) -> &[CameraGeometry] {
        let t_arch_head = self.stage.true_t_arch_head();
        let stale = self
            .geometry
            .as_ref()
            .is_none_or(|(pose, _)| *pose != t_arch_head);
        if stale {
            let t_arch_scanner = t_arch_head * self.rig.t_head_scanner;
            let Some(proj) = self.rig.rig.projector.as_ref() else {
                return &[];
            };
            let projector = PlacedDevice {
                model: proj.model.clone(),
                t_arch_device: t_arch_scanner * proj.t_scanner_device,
                focus_mm: self.rig.focus_mm,
            };
            let focus_point = Point3::new(0.0, 0.0, self.rig.focus_mm);
            let cams: Vec<CameraGeometry> = self
                .rig
                .rig
                .cameras
                .iter()
                .map(|c| {
                    let t_head_cam = self.rig.t_head_scanner * c.t_scanner_device;
                    let placed = PlacedDevice {
                        model: c.model.clone(),
                        t_arch_device: t_arch_scanner * c.t_scanner_device,
                        focus_mm: (focus_point - Point3::from(t_head_cam.translation.vector))
                            .norm(),
                    };
                    camera_geometry(
                        self.scene,
                        &placed,
                        &projector,
                        &self.effects,
                        (self.casting, self.threads),
                        &self.cancel,
                    )
                })
                .collect();
            let union = |pick: fn(&CameraGeometry) -> &Vec<u32>| {
                let mut all: Vec<u32> = cams.iter().flat_map(|g| pick(g).iter().copied()).collect();
                all.sort_unstable();
                all.dedup();
                all
            };
            self.poses.push(PoseTruth {
                t_arch_scanner,
                seen_triangles: union(|g| &g.seen_triangles),
                measurable_triangles: union(|g| &g.measurable_triangles),
            });
            self.geometry = Some((t_arch_head, cams));
            self.planes = None;
        }
        self.geometry.as_ref().map_or(&[], |(_, g)| &g[..])
    }
}

impl Projector for SimScanner<'_> {
    fn projector_size(&self) -> (u32, u32) {
        self.rig
            .rig
            .projector
            .as_ref()
            .map_or((0, 0), |p| (p.model.width, p.model.height))
    }

    fn show(&mut self, pixels: &[u8]) -> Result<()> {
        let size = self.projector_size();
        if pixels.len() != size.0 as usize * size.1 as usize {
            return Err(Error::Device(format!(
                "projector frame of {} bytes for a {}x{} projector",
                pixels.len(),
                size.0,
                size.1
            )));
        }
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for g in self.geometry() {
            lo = lo.min(g.projector_sigma_range.0);
            hi = hi.max(g.projector_sigma_range.1);
        }
        if !lo.is_finite() {
            lo = 0.0;
        }
        let proj_fx = self.rig.rig.projector.as_ref().map_or(1.0, |p| p.model.fx);
        let mm_per_px = self.rig.focus_mm / proj_fx;
        let scatter_mm =
            super::arch::Material::Enamel.optics().scatter_mm * self.effects.subsurface;
        self.planes = Some(projector_planes(
            pixels,
            size,
            &self.effects,
            (lo, hi.max(lo)),
            scatter_mm / mm_per_px,
            self.threads,
        ));
        Ok(())
    }
}

impl Cameras for SimScanner<'_> {
    fn camera_names(&self) -> Vec<String> {
        self.rig
            .rig
            .cameras
            .iter()
            .map(|c| c.name.clone())
            .collect()
    }

    fn bit_depth(&self) -> u32 {
        self.effects.bits
    }

    fn capture(&mut self) -> Result<Vec<GrayImage>> {
        if self.cancel.is_cancelled() {
            return Err(Error::Cancelled);
        }
        self.geometry();
        // A cancel during the casting leaves it incomplete: not to be used.
        if self.cancel.is_cancelled() {
            self.geometry = None;
            return Err(Error::Cancelled);
        }
        let (Some(planes), Some((_, cams))) = (&self.planes, &self.geometry) else {
            return Err(Error::Device(
                "capture before any projector frame was shown".into(),
            ));
        };
        let capture = self.captures;
        self.captures += 1;
        Ok(cams
            .iter()
            .enumerate()
            .map(|(k, g)| {
                let light = irradiance(g, planes, self.threads);
                expose(
                    g,
                    &light,
                    &self.effects,
                    &[capture, k as u64],
                    self.seed,
                    self.threads,
                )
            })
            .collect())
    }
}

impl Stage for SimScanner<'_> {
    fn start_move(&mut self, target_steps: [i64; 2]) -> Result<()> {
        self.stage.start_move(target_steps)
    }

    fn status(&mut self) -> Result<StageStatus> {
        self.stage.status()
    }

    fn set_tilt(&mut self, tilt_rad: f64) -> Result<()> {
        self.stage.set_tilt(tilt_rad)
    }

    fn set_plate(&mut self, plate: Plate) -> Result<()> {
        self.stage.set_plate(plate)
    }
}
