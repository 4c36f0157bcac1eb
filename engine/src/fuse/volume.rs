//! The sparse TSDF volume: 8×8×8-voxel blocks allocated only where some point's truncation
//! band reaches, found by block coordinates, held to a memory budget.

use arch3d_kernels::tsdf::{VolumeSpec, BLOCK_EDGE, BLOCK_VOXELS};

use crate::cellhash::CellMap;
use crate::{Error, Result};

/// Bytes one voxel takes (tsdf and weight, f32 each).
pub const VOXEL_BYTES: usize = 8;

/// A sparse volume of blocks.
#[derive(Debug, Clone)]
pub struct Volume {
    /// Layout and limits.
    pub spec: VolumeSpec,
    /// Block coordinates (x, y, z, unused), in allocation order.
    pub blocks: Vec<[i32; 4]>,
    /// (tsdf, weight) per voxel, block after block, x fastest within a block.
    pub voxels: Vec<[f32; 2]>,
    index: CellMap<u32>,
}

/// The block holding voxel cell `c`, and the voxel's index within it.
fn split(c: [i32; 3]) -> ([i32; 3], usize) {
    let e = BLOCK_EDGE as i32;
    let b = [c[0].div_euclid(e), c[1].div_euclid(e), c[2].div_euclid(e)];
    let l = [c[0].rem_euclid(e), c[1].rem_euclid(e), c[2].rem_euclid(e)];
    (b, (l[0] + e * (l[1] + e * l[2])) as usize)
}

impl Volume {
    /// The blocks that every point's truncation band touches (points in the volume's frame,
    /// mm), refused when they would take more than `budget_bytes`.
    pub fn allocate(
        spec: VolumeSpec,
        points: impl Iterator<Item = [f32; 3]>,
        budget_bytes: usize,
    ) -> Result<Self> {
        if !(spec.voxel > 0.0 && spec.truncation > 0.0) {
            return Err(Error::Usage(format!(
                "voxel {} mm and truncation {} mm must be positive",
                spec.voxel, spec.truncation
            )));
        }
        let block_mm = spec.voxel * BLOCK_EDGE as f32;
        let max_blocks = budget_bytes / (BLOCK_VOXELS * VOXEL_BYTES);
        let mut index: CellMap<u32> = CellMap::default();
        let mut blocks = Vec::new();
        for p in points {
            // The band around p spans at most two blocks per axis (truncation < block side).
            let lo: Vec<i32> = (0..3)
                .map(|k| ((p[k] - spec.origin[k] - spec.truncation) / block_mm).floor() as i32)
                .collect();
            let hi: Vec<i32> = (0..3)
                .map(|k| ((p[k] - spec.origin[k] + spec.truncation) / block_mm).floor() as i32)
                .collect();
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        if let std::collections::hash_map::Entry::Vacant(e) = index.entry([x, y, z])
                        {
                            if blocks.len() >= max_blocks {
                                return Err(Error::Usage(format!(
                                    "the TSDF volume needs more than {max_blocks} blocks of {BLOCK_VOXELS} voxels of {:.0} µm ({} MB budget): use larger voxels or a larger budget",
                                    1000.0 * spec.voxel,
                                    budget_bytes >> 20
                                )));
                            }
                            e.insert(blocks.len() as u32);
                            blocks.push([x, y, z, 0]);
                        }
                    }
                }
            }
        }
        let voxels = vec![[0.0f32; 2]; blocks.len() * BLOCK_VOXELS];
        Ok(Self {
            spec,
            blocks,
            voxels,
            index,
        })
    }

    /// (tsdf, weight) of voxel cell `c`, or `None` where no block was allocated.
    pub fn voxel(&self, c: [i32; 3]) -> Option<[f32; 2]> {
        let (b, l) = split(c);
        self.index
            .get(&b)
            .map(|&i| self.voxels[i as usize * BLOCK_VOXELS + l])
    }

    /// The centre of voxel cell `c` (mm).
    pub fn centre(&self, c: [i32; 3]) -> [f64; 3] {
        let s = &self.spec;
        std::array::from_fn(|k| f64::from(s.origin[k]) + f64::from(c[k]) * f64::from(s.voxel))
    }

    /// Bytes the voxels take.
    pub fn bytes(&self) -> usize {
        self.voxels.len() * VOXEL_BYTES
    }

    /// Every allocated voxel cell with its value, block by block.
    pub fn cells(&self) -> impl Iterator<Item = ([i32; 3], [f32; 2])> + '_ {
        let e = BLOCK_EDGE as i32;
        self.blocks.iter().enumerate().flat_map(move |(bi, b)| {
            (0..BLOCK_VOXELS).map(move |l| {
                let l32 = l as i32;
                let c = [
                    b[0] * e + l32 % e,
                    b[1] * e + (l32 / e) % e,
                    b[2] * e + l32 / (e * e),
                ];
                (c, self.voxels[bi * BLOCK_VOXELS + l])
            })
        })
    }
}
