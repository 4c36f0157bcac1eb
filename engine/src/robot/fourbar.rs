//! The planar four-bar linkage of the implant robot (Arch3D §5), solved by Freudenstein's
//! equation. Ground pivots A = (0, 0) and D = (d, 0) on the frame; the crank AB (length a) at
//! angle θ from AD is the driven "first bar"; the coupler BC (b); the rocker DC (c) at angle ψ
//! is the "third bar" that carries the drill's slide. Closing |BC| = b gives
//! K1 cos ψ − K2 cos θ + K3 = cos(θ − ψ), K1 = d/a, K2 = d/c, K3 = (a² − b² + c² + d²)/(2ac),
//! which for a given θ has two solutions ψ, one per assembly branch; where they meet the
//! coupler and rocker are collinear (a dead centre) and the rocker's motion is lost.

use serde::{Deserialize, Serialize};

/// The linkage's bar lengths and its assembly branch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FourBar {
    /// Frame AD between the ground pivots (mm).
    pub ground_mm: f64,
    /// Crank AB, the driven first bar (mm).
    pub crank_mm: f64,
    /// Coupler BC (mm).
    pub coupler_mm: f64,
    /// Rocker DC, the third bar carrying the slide (mm).
    pub rocker_mm: f64,
    /// The assembly branch, +1 or −1: the sign of the arccosine in the rocker's solution
    /// (+1: C on the left of B→D, the open configuration when the crank points up).
    pub branch: i8,
}

/// Why the linkage has no usable position at an angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FourBarFault {
    /// The bars cannot meet: the coupler is too short or too long for this crank angle.
    CannotClose,
    /// The coupler and rocker are within the margin of collinear (transmission angle, rad).
    NearDeadCentre(f64),
}

impl std::fmt::Display for FourBarFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::CannotClose => write!(f, "the four bars cannot close"),
            Self::NearDeadCentre(mu) => write!(
                f,
                "transmission angle {:.1}°: too near a dead centre",
                mu.to_degrees()
            ),
        }
    }
}

/// `A cos x + B sin x = C`: x = atan2(B, A) + sign · acos(C / √(A² + B²)), or `None` where no
/// real solution exists.
fn solve_trig(a: f64, b: f64, c: f64, sign: f64) -> Option<f64> {
    let r = a.hypot(b);
    if !(r > 0.0) || c.abs() > r {
        return None;
    }
    Some(b.atan2(a) + sign * (c / r).clamp(-1.0, 1.0).acos())
}

/// The angle in (−π, π].
pub fn wrap(angle: f64) -> f64 {
    let w = angle.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

impl FourBar {
    fn k(&self) -> [f64; 3] {
        let (a, b, c, d) = (
            self.crank_mm,
            self.coupler_mm,
            self.rocker_mm,
            self.ground_mm,
        );
        [
            d / a,
            d / c,
            (a * a - b * b + c * c + d * d) / (2.0 * a * c),
        ]
    }

    /// The rocker angle ψ for crank angle θ on this branch (rad).
    pub fn rocker_angle(&self, crank_rad: f64) -> Result<f64, FourBarFault> {
        let [k1, k2, k3] = self.k();
        let (s, c) = crank_rad.sin_cos();
        solve_trig(k1 - c, -s, k2 * c - k3, f64::from(self.branch))
            .map(wrap)
            .ok_or(FourBarFault::CannotClose)
    }

    /// The crank angles θ that put the rocker at ψ on this branch (rad): none, one, or two
    /// (a rocker swings to and fro while the crank turns once, so most rocker angles come
    /// twice; a crank range in which the rocker moves one way holds one of them).
    pub fn crank_angles(&self, rocker_rad: f64) -> Vec<f64> {
        let [k1, k2, k3] = self.k();
        let (s, c) = rocker_rad.sin_cos();
        [1.0, -1.0]
            .into_iter()
            .filter_map(|sign| solve_trig(k2 + c, s, k1 * c + k3, sign))
            .map(wrap)
            .filter(|&theta| {
                self.rocker_angle(theta)
                    .is_ok_and(|psi| wrap(psi - rocker_rad).abs() < 1e-9)
            })
            .collect()
    }

    /// The transmission angle μ at crank angle θ: between the coupler and the rocker (rad,
    /// 0..π); 0 and π are the dead centres.
    pub fn transmission_angle(&self, crank_rad: f64) -> f64 {
        let (a, b, c, d) = (
            self.crank_mm,
            self.coupler_mm,
            self.rocker_mm,
            self.ground_mm,
        );
        let bd2 = a * a + d * d - 2.0 * a * d * crank_rad.cos();
        ((b * b + c * c - bd2) / (2.0 * b * c))
            .clamp(-1.0, 1.0)
            .acos()
    }

    /// ψ at θ, refused within `margin_rad` of a dead centre.
    pub fn checked_rocker_angle(
        &self,
        crank_rad: f64,
        margin_rad: f64,
    ) -> Result<f64, FourBarFault> {
        let psi = self.rocker_angle(crank_rad)?;
        let mu = self.transmission_angle(crank_rad);
        if mu < margin_rad || mu > std::f64::consts::PI - margin_rad {
            return Err(FourBarFault::NearDeadCentre(mu));
        }
        Ok(psi)
    }

    /// The joints B and C in the linkage plane (mm) at crank angle θ and rocker angle ψ.
    pub fn joints(&self, crank_rad: f64, rocker_rad: f64) -> ([f64; 2], [f64; 2]) {
        let b = [
            self.crank_mm * crank_rad.cos(),
            self.crank_mm * crank_rad.sin(),
        ];
        let c = [
            self.ground_mm + self.rocker_mm * rocker_rad.cos(),
            self.rocker_mm * rocker_rad.sin(),
        ];
        (b, c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn linkage(branch: i8) -> FourBar {
        FourBar {
            ground_mm: 40.0,
            crank_mm: 20.0,
            coupler_mm: 45.0,
            rocker_mm: 30.0,
            branch,
        }
    }

    /// On both branches, at every crank angle where the loop closes, the coupler has its
    /// length to 1e-12 mm and the inverse solutions include the crank angle to 1e-9 rad;
    /// the two branches are mirror images about the line BD.
    #[test]
    fn both_branches_close_and_invert() {
        for branch in [1, -1] {
            let f = linkage(branch);
            let mut closed = 0;
            for k in 0..720 {
                let theta = wrap(k as f64 * 0.5f64.to_radians());
                let Ok(psi) = f.rocker_angle(theta) else {
                    continue;
                };
                closed += 1;
                let (b, c) = f.joints(theta, psi);
                let bc = (c[0] - b[0]).hypot(c[1] - b[1]);
                assert!(
                    (bc - f.coupler_mm).abs() < 1e-12,
                    "branch {branch} θ {theta}: {bc}"
                );
                let back = f.crank_angles(psi);
                assert!(
                    back.iter().any(|b| wrap(b - theta).abs() < 1e-9),
                    "θ {theta} back {back:?}"
                );
            }
            // 20 + 40 < 45 + 30: a crank-rocker (Grashof, shortest bar the crank) turns fully.
            assert_eq!(closed, 720, "branch {branch}");
        }
        let (up, down) = (linkage(1), linkage(-1));
        let theta = 1.0;
        assert!((up.rocker_angle(theta).unwrap() - down.rocker_angle(theta).unwrap()).abs() > 0.1);
    }

    /// A coupler too long for the other bars never closes; near a dead centre the checked
    /// solution is refused with the transmission angle.
    #[test]
    fn no_closure_and_dead_centres_are_named() {
        let long = FourBar {
            coupler_mm: 100.0,
            ..linkage(1)
        };
        assert_eq!(long.rocker_angle(0.3), Err(FourBarFault::CannotClose));
        // The crank-rocker's transmission angle is nearest 0 or π at one crank angle: a margin
        // beyond that angle refuses it there, no margin accepts it.
        let f = linkage(1);
        let worst = (0..3600)
            .map(|k| k as f64 * 0.1f64.to_radians())
            .map(|t| (t, f.transmission_angle(t)))
            .map(|(t, mu)| (t, mu.min(std::f64::consts::PI - mu)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("angles");
        let margin = worst.1 + 0.05;
        assert!(matches!(
            f.checked_rocker_angle(worst.0, margin),
            Err(FourBarFault::NearDeadCentre(_))
        ));
        assert!(f.checked_rocker_angle(worst.0, 0.0).is_ok());
    }
}
