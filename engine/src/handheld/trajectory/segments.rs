//! Which stretches of a scan the solved trajectory places in one frame: knot spans linked by
//! enough pairs belong together, and so do spans that the IMU alone ties, across a stretch
//! without links no longer than the reach. Beyond it the dead reckoning drifts past the match
//! radius (the solve has lost track), so what follows is placed only by the IMU and is not
//! registered, however well its own pairs fit, unless later pairs tie it back (a loop closed
//! over an earlier pass).

use super::matching::linked_spans;
use super::{Pair, Sample, Trajectory, TrajectoryOptions};
use crate::disjoint::DisjointSets;

/// The segment of each knot span of a trajectory: spans that share one are in one frame.
pub struct Segments<'a> {
    trajectory: &'a Trajectory,
    of_span: Vec<usize>,
}

impl Segments<'_> {
    /// The segment of the moment `t`, s.
    pub fn of(&self, t: f64) -> usize {
        self.of_span[self.trajectory.locate(t).0]
    }
}

/// The segments of `trajectory`'s knot spans by `pairs` among `samples`.
pub fn segments<'a>(
    samples: &[Sample],
    pairs: &[Pair],
    trajectory: &'a Trajectory,
    options: &TrajectoryOptions,
) -> Segments<'a> {
    let spans = trajectory.position_mm.len().saturating_sub(1).max(1);
    let span = |t: f64| trajectory.locate(t).0;
    let mut sets = DisjointSets::new(spans);
    let mut linked = vec![false; spans];
    for (a, b) in linked_spans(samples, pairs, span, options.min_link_pairs) {
        sets.join(a, b);
        linked[a] = true;
        linked[b] = true;
    }
    // Linked spans with at most the reach between them (in IMU-only time) are tied by the
    // IMU, and so are the spans between them.
    let longest_gap = (options.reach_s / trajectory.knot_s).floor() as usize;
    let mut last_linked: Option<usize> = None;
    for k in (0..spans).filter(|&k| linked[k]) {
        if let Some(j) = last_linked {
            if k - j <= longest_gap {
                (j..k).for_each(|m| sets.join(m, m + 1));
            }
        }
        last_linked = Some(k);
    }
    Segments {
        trajectory,
        of_span: (0..spans).map(|k| sets.root(k)).collect(),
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
        // 17 knots 0.125 s apart: 16 spans.
        let trajectory = Trajectory::flat(17);
        let at_span = |k: usize| 0.125 * k as f64 + 0.01;
        let apart = segments(&samples, &pairs, &trajectory, &options);
        assert!((0..4).all(|k| apart.of(at_span(k)) == apart.of(at_span(0))));
        assert!((12..16).all(|k| apart.of(at_span(k)) == apart.of(at_span(12))));
        assert_ne!(apart.of(at_span(0)), apart.of(at_span(12)));
        link(0.06 + 0.125 * 14.0, 0.19, &mut samples, &mut pairs);
        let closed = segments(&samples, &pairs, &trajectory, &options);
        assert_eq!(closed.of(at_span(0)), closed.of(at_span(12)));
    }
}
