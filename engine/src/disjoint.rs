//! Disjoint sets (union–find with path halving): which items belong together once pairs of
//! them have been joined — a mesh's connected components, a scan's segments.

/// Disjoint sets over the items `0..n` (at most `u32::MAX` of them).
#[derive(Debug, Clone)]
pub struct DisjointSets(Vec<u32>);

impl DisjointSets {
    /// `n` items, each in a set of its own.
    pub fn new(n: usize) -> Self {
        Self((0..n as u32).collect())
    }

    /// The representative of `k`'s set (shortening the path to it on the way).
    pub fn root(&mut self, k: usize) -> usize {
        let mut k = k as u32;
        while self.0[k as usize] != k {
            self.0[k as usize] = self.0[self.0[k as usize] as usize];
            k = self.0[k as usize];
        }
        k as usize
    }

    /// Puts `a`'s and `b`'s sets together.
    pub fn join(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.root(a), self.root(b));
        self.0[ra.max(rb)] = ra.min(rb) as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Joined items share a root; others keep their own.
    #[test]
    fn joined_items_share_a_root() {
        let mut sets = DisjointSets::new(5);
        sets.join(0, 3);
        sets.join(3, 4);
        assert_eq!(sets.root(4), sets.root(0));
        assert_ne!(sets.root(1), sets.root(0));
        assert_ne!(sets.root(1), sets.root(2));
    }
}
