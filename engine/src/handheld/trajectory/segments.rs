//! Which stretches of a scan the solved trajectory places in one frame: knot spans linked by
//! enough pairs belong together, and so do spans that the IMU alone ties, across a stretch
//! without links no longer than the reach. Beyond it the dead reckoning drifts past the match
//! radius (the solve has lost track), so what follows is placed only by the IMU and is not
//! registered, however well its own pairs fit, unless later pairs tie it back (a loop closed
//! over an earlier pass).

use super::{Pair, Sample, TrajectoryOptions};

/// The segment of each knot span: spans that share one are in one frame.
pub fn segments(
    samples: &[Sample],
    pairs: &[Pair],
    (t0_s, knot_s, spans): (f64, f64, usize),
    options: &TrajectoryOptions,
) -> Vec<usize> {
    let span = |t: f64| (((t - t0_s) / knot_s).max(0.0) as usize).min(spans.max(1) - 1);
    let mut counts = std::collections::HashMap::<(usize, usize), usize>::new();
    for p in pairs {
        let (a, b) = (
            span(samples[p.from as usize].t_s),
            span(samples[p.to as usize].t_s),
        );
        if a != b {
            *counts.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut sets = Sets::new(spans);
    let mut linked = vec![false; spans];
    for (&(a, b), &n) in &counts {
        if n >= options.min_link_pairs {
            sets.join(a, b);
            linked[a] = true;
            linked[b] = true;
        }
    }
    // Linked spans with at most the reach between them (in IMU-only time) are tied by the
    // IMU, and so are the spans between them.
    let longest_gap = (options.reach_s / knot_s).floor() as usize;
    let mut last_linked: Option<usize> = None;
    for k in (0..spans).filter(|&k| linked[k]) {
        if let Some(j) = last_linked {
            if k - j <= longest_gap {
                (j..k).for_each(|m| sets.join(m, m + 1));
            }
        }
        last_linked = Some(k);
    }
    (0..spans).map(|k| sets.root(k)).collect()
}

/// Disjoint sets (union–find with path halving).
struct Sets(Vec<usize>);

impl Sets {
    fn new(n: usize) -> Self {
        Self((0..n).collect())
    }

    fn root(&mut self, mut k: usize) -> usize {
        while self.0[k] != k {
            self.0[k] = self.0[self.0[k]];
            k = self.0[k];
        }
        k
    }

    fn join(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.root(a), self.root(b));
        self.0[ra.max(rb)] = ra.min(rb);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn at(t_s: f64) -> Sample {
        Sample {
            t_s,
            sensor_mm: Vector3::zeros(),
            arm_mm: Vector3::zeros(),
            normal: Vector3::z(),
            view: Vector3::z(),
            laser_normal: Vector3::y(),
            strip: 0,
        }
    }

    /// Spans 0–3 linked among themselves, none linked for 1 s (past the 0.5 s reach), spans
    /// 12–15 linked among themselves: two segments; a loop's pairs from span 14 back to span
    /// 1 make them one.
    #[test]
    fn a_stretch_without_links_past_the_reach_cuts_the_scan() {
        let options = TrajectoryOptions::default();
        let mut samples = Vec::new();
        let mut pairs = Vec::new();
        let link = |ta: f64, tb: f64, samples: &mut Vec<Sample>, pairs: &mut Vec<Pair>| {
            for _ in 0..options.min_link_pairs {
                samples.push(at(ta));
                samples.push(at(tb));
                let n = samples.len() as u32;
                pairs.push(Pair {
                    from: n - 1,
                    to: n - 2,
                });
            }
        };
        // Each span k linked to span k + 1.
        for k in (0..3).chain(12..15) {
            let t = 0.06 + 0.125 * k as f64;
            link(t, t + 0.13, &mut samples, &mut pairs);
        }
        let apart = segments(&samples, &pairs, (0.0, 0.125, 16), &options);
        assert!(apart[..4].iter().all(|&s| s == apart[0]));
        assert!(apart[12..].iter().all(|&s| s == apart[12]));
        assert_ne!(apart[0], apart[12]);
        link(0.06 + 0.125 * 14.0, 0.19, &mut samples, &mut pairs);
        let closed = segments(&samples, &pairs, (0.0, 0.125, 16), &options);
        assert_eq!(closed[0], closed[12]);
    }
}
