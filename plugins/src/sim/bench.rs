//! The simulator's ray casting timed both ways on one view of an arch: every ray through the
//! hierarchy one at a time, and the fans of [`super::fan`]; the two must see the same.

use std::time::Instant;

use arch3d_engine::device::Stage;
use arch3d_engine::Result;

use super::arch::{generate, ArchParams, Jaw};
use super::optics::{Casting, Scene};
use super::scan::{
    config_rig, plate_for, sim_scanner, stage_calibration, steps_over, view_targets, SimScanConfig,
};
use super::stage::StageFaults;

/// What `arch3d bench sim-cast` measured.
#[derive(Debug, Clone, PartialEq)]
pub struct CastingBench {
    /// Triangles of the arch.
    pub triangles: usize,
    /// Camera sub-pixel rays of the view (every camera), each with its shadow ray when lit.
    pub rays: usize,
    /// Wall time of the view's geometry cast one ray at a time, s.
    pub traversal_s: f64,
    /// The same with fans, s.
    pub fans_s: f64,
    /// Sub-pixel rays whose view of the projector differs between the two.
    pub differing_rays: usize,
}

/// Casts the view over the middle of the `jaw` arch of `seed` (the modern rig) both ways.
pub fn bench_casting(jaw: Jaw, seed: u64, threads: usize) -> Result<CastingBench> {
    let config = SimScanConfig::new(jaw, 1, seed);
    let arch = generate(&ArchParams {
        grid_mm: config.grid_mm,
        ..ArchParams::new(jaw, seed)
    });
    let scene = Scene::new(arch.mesh.clone(), arch.materials.clone());
    let rig = config_rig(&config);
    let calibration = stage_calibration(&arch, jaw, &rig);
    let target = view_targets(&arch, 1)[0];
    let steps = steps_over(&calibration, &rig, jaw, target);
    let run = |casting: Casting| -> Result<_> {
        let mut scanner = sim_scanner(
            &scene,
            &config,
            &rig,
            calibration.clone(),
            StageFaults::none(),
            threads,
        )?
        .with_casting(casting);
        scanner.set_plate(plate_for(jaw))?;
        scanner.start_move(steps)?;
        let t = Instant::now();
        scanner.geometry();
        Ok((t.elapsed().as_secs_f64(), scanner))
    };
    let (traversal_s, mut traversal) = run(Casting::Traversal)?;
    let (fans_s, mut fans) = run(Casting::Fans)?;
    let by_traversal = traversal.geometry();
    let by_fans = fans.geometry();
    Ok(CastingBench {
        triangles: arch.mesh.triangles.len(),
        rays: by_fans.iter().map(|g| g.rays()).sum(),
        traversal_s,
        fans_s,
        differing_rays: by_fans
            .iter()
            .zip(by_traversal)
            .map(|(a, b)| a.differing_rays(b))
            .sum(),
    })
}
