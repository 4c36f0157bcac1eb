//! A fast hash for integer grid keys (fusion's blocks and cells, the trueness grids' cells). The
//! standard SipHash resists crafted keys, which grid coordinates are not, and costs several
//! times more: fusion and the reports look up tens of millions of them.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// Multiply–rotate hashing of the words written (the `FxHash` scheme of rustc).
#[derive(Debug, Default, Clone, Copy)]
pub struct CellHasher(u64);

/// An odd constant with well-spread bits (from rustc's FxHash).
const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl Hasher for CellHasher {
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(4) {
            let mut word = [0u8; 4];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u32(u32::from_le_bytes(word));
        }
    }

    fn write_u32(&mut self, word: u32) {
        self.0 = (self.0.rotate_left(5) ^ u64::from(word)).wrapping_mul(SEED);
    }

    fn write_i32(&mut self, word: i32) {
        self.write_u32(word as u32);
    }

    fn write_u64(&mut self, word: u64) {
        self.write_u32(word as u32);
        self.write_u32((word >> 32) as u32);
    }

    fn write_usize(&mut self, word: usize) {
        self.write_u64(word as u64);
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

/// A map with integer keys, hashed by [`CellHasher`].
pub type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<CellHasher>>;

/// A map keyed by grid coordinates.
pub type CellMap<V> = FastMap<[i32; 3], V>;

#[cfg(test)]
mod tests {
    use super::*;

    /// Neighbouring coordinates spread over the table: no two of a 32³ cube collide in 64 bits.
    #[test]
    fn neighbouring_cells_hash_apart() {
        let mut seen = std::collections::HashSet::new();
        for z in 0..32 {
            for y in 0..32 {
                for x in 0..32 {
                    let mut h = CellHasher::default();
                    std::hash::Hash::hash(&[x, y, z], &mut h);
                    assert!(seen.insert(h.finish()), "({x}, {y}, {z}) collides");
                }
            }
        }
        let mut map: CellMap<u32> = CellMap::default();
        map.insert([-1, 2, 3], 7);
        assert_eq!(map.get(&[-1, 2, 3]), Some(&7));
    }
}
