//! Forward and inverse kinematics of the 2+1 DOF implant robot on the slider stage (Arch3D §5;
//! the reading is in `docs/robot.md`). Robot frame: x along the linkage frame's long axis (the
//! roll axis, through the ground pivots A at the origin and D at (d, 0, 0)). The linkage's plane
//! has in-plane coordinates (x, w); rolled by φ about x, w points along (0, −sin φ, −cos φ)
//! (straight down at φ = 0). The drill's axis runs through the slide's point on the rocker
//! (`along_mm` from D along the rocker, `offset_mm` to its left) at `angle` from the rocker's
//! direction; the manual slide moves the drill along it. The stage moves the robot's base by
//! (x, y) along the arch frame's axes.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::drive::Drive;
use super::fourbar::{wrap, FourBar, FourBarFault};

/// Where the drill's axis sits on the rocker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tool {
    /// Distance from the rocker's ground pivot D along the rocker to the slide (mm).
    pub along_mm: f64,
    /// Offset of the axis from the rocker's line, to its left in the linkage plane (mm).
    pub offset_mm: f64,
    /// Angle of the drill's axis from the rocker's direction, in the linkage plane (rad).
    pub angle_rad: f64,
}

/// The joints the robot controls (the manual slide apart).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joints {
    /// Stage translation along the arch frame's x and y (mm).
    pub stage_mm: [f64; 2],
    /// Crank angle θ, the four-bar's input (rad).
    pub crank_rad: f64,
    /// Roll φ of the linkage frame about its long axis (rad).
    pub roll_rad: f64,
}

/// A drill axis: a point on it and its unit direction, towards the apex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    /// A point on the axis (mm).
    pub point: Point3<f64>,
    /// Unit direction (drilling direction).
    pub direction: Unit<Vector3<f64>>,
}

impl Axis {
    /// The distance of `p` from the axis line (mm).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        let d = p - self.point;
        (d - self.direction.into_inner() * d.dot(&self.direction)).norm()
    }
}

/// Joint ranges and margins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Crank angle range (rad).
    pub crank_rad: [f64; 2],
    /// Roll range (rad).
    pub roll_rad: [f64; 2],
    /// Stage travel along x and y, [min, max] each (mm).
    pub stage_mm: [[f64; 2]; 2],
    /// Slide travel along the drill axis from its point on the rocker (mm).
    pub slide_mm: [f64; 2],
    /// The least transmission angle kept from a dead centre (rad).
    pub min_transmission_rad: f64,
}

/// Why a target axis cannot be reached.
#[derive(Debug, Clone, PartialEq)]
pub enum Unreachable {
    /// The linkage cannot take the angle the axis asks for.
    Linkage(FourBarFault),
    /// A joint would leave its range: which, the value, the range.
    Limit(&'static str, f64, [f64; 2]),
    /// The axis is too near horizontal for the stage to carry it onto the entry.
    Horizontal,
}

impl std::fmt::Display for Unreachable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Linkage(fault) => write!(f, "{fault}"),
            Self::Limit(joint, v, [lo, hi]) => {
                write!(f, "{joint} {v:.4} outside its range [{lo:.4}, {hi:.4}]")
            }
            Self::Horizontal => write!(f, "the axis is within 5° of horizontal"),
        }
    }
}

/// The robot's geometry: linkage, tool, mounting and limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot {
    /// The four-bar linkage.
    pub four_bar: FourBar,
    /// The drill axis on the rocker.
    pub tool: Tool,
    /// The robot's base in the arch frame with the stage at (0, 0).
    pub t_arch_robot_home: Isometry3<f64>,
    /// The motors, rods and encoders.
    pub drive: Drive,
    /// Joint ranges and margins.
    pub limits: Limits,
}

/// The linkage-plane (x, w) coordinates of the rocker's slide point and of the drill's
/// direction, at rocker angle ψ.
fn plane_tool(robot: &Robot, rocker_rad: f64) -> ([f64; 2], [f64; 2]) {
    let t = &robot.tool;
    let (s, c) = rocker_rad.sin_cos();
    let point = [
        robot.four_bar.ground_mm + t.along_mm * c - t.offset_mm * s,
        t.along_mm * s + t.offset_mm * c,
    ];
    let alpha = rocker_rad + t.angle_rad;
    (point, [alpha.cos(), alpha.sin()])
}

/// The linkage-plane coordinates (x, w) in the robot frame, rolled by φ.
fn rolled(p: [f64; 2], roll_rad: f64) -> Vector3<f64> {
    let (s, c) = roll_rad.sin_cos();
    Vector3::new(p[0], -p[1] * s, -p[1] * c)
}

fn within(joint: &'static str, v: f64, range: [f64; 2]) -> Result<(), Unreachable> {
    if v >= range[0] && v <= range[1] {
        Ok(())
    } else {
        Err(Unreachable::Limit(joint, v, range))
    }
}

impl Robot {
    /// The drill axis (through the slide's point on the rocker, arch frame) at `joints`;
    /// refused near a dead centre or where the linkage cannot close.
    pub fn forward(&self, joints: &Joints) -> Result<Axis, Unreachable> {
        let psi = self
            .four_bar
            .checked_rocker_angle(joints.crank_rad, self.limits.min_transmission_rad)
            .map_err(Unreachable::Linkage)?;
        let (p, d) = plane_tool(self, psi);
        let stage = Translation3::new(joints.stage_mm[0], joints.stage_mm[1], 0.0);
        let t = stage * self.t_arch_robot_home;
        Ok(Axis {
            point: t * Point3::from(rolled(p, joints.roll_rad)),
            direction: Unit::new_normalize(t.rotation * rolled(d, joints.roll_rad)),
        })
    }

    /// The joints the robot's counters and encoders stand for: the stage from its step
    /// counters, crank and roll from the encoders.
    pub fn joints_at(&self, stage_steps: [i64; 2], encoder_counts: [i64; 2]) -> Joints {
        let [crank_rad, roll_rad] = self.drive.encoder_angles(encoder_counts);
        Joints {
            stage_mm: self.drive.stage_mm(stage_steps),
            crank_rad,
            roll_rad,
        }
    }

    /// Whether `joints` are within every range (stage, crank, roll), naming the first not.
    pub fn check_limits(&self, joints: &Joints) -> Result<(), Unreachable> {
        within("stage x", joints.stage_mm[0], self.limits.stage_mm[0])?;
        within("stage y", joints.stage_mm[1], self.limits.stage_mm[1])?;
        within("crank", joints.crank_rad, self.limits.crank_rad)?;
        within("roll", joints.roll_rad, self.limits.roll_rad)
    }

    /// The joints that put the drill axis through `entry` along `direction` (arch frame),
    /// within every limit, and the slide's travel from its point on the rocker to the entry
    /// (mm). Of the two rolls that give a direction (φ and φ + π with the mirrored angle),
    /// the one within the roll range.
    pub fn inverse(
        &self,
        entry: &Point3<f64>,
        direction: &Unit<Vector3<f64>>,
    ) -> Result<(Joints, f64), Unreachable> {
        let rotation: UnitQuaternion<f64> = self.t_arch_robot_home.rotation;
        let v = rotation.inverse() * direction.into_inner();
        // dir = (cos α, −sin α sin φ, −sin α cos φ), α = ψ + tool angle.
        let sin_alpha = v.y.hypot(v.z);
        let mut last = Unreachable::Limit("roll", f64::NAN, self.limits.roll_rad);
        for sign in [1.0, -1.0] {
            let alpha = v.x.atan2(sign * sin_alpha);
            let alpha = std::f64::consts::FRAC_PI_2 - alpha;
            let roll = wrap((-sign * v.y).atan2(-sign * v.z));
            if let Err(e) = within("roll", roll, self.limits.roll_rad) {
                last = e;
                continue;
            }
            let psi = wrap(alpha - self.tool.angle_rad);
            // The crank range holds one of the (up to two) cranks for ψ: the rocker moves one
            // way over it.
            let cranks = self.four_bar.crank_angles(psi);
            let Some(crank) = cranks
                .iter()
                .copied()
                .find(|c| within("crank", *c, self.limits.crank_rad).is_ok())
            else {
                return Err(match cranks.first() {
                    Some(&c) => Unreachable::Limit("crank", c, self.limits.crank_rad),
                    None => Unreachable::Linkage(FourBarFault::CannotClose),
                });
            };
            self.four_bar
                .checked_rocker_angle(crank, self.limits.min_transmission_rad)
                .map_err(Unreachable::Linkage)?;
            let joints = Joints {
                stage_mm: [0.0, 0.0],
                crank_rad: crank,
                roll_rad: roll,
            };
            let home = self.forward(&joints)?;
            let dz = home.direction.z;
            if dz.abs() < 5f64.to_radians().sin() {
                return Err(Unreachable::Horizontal);
            }
            // home.point + stage + t·direction = entry: z fixes t, then x and y the stage.
            let t = (entry.z - home.point.z) / dz;
            let stage = [
                entry.x - home.point.x - t * home.direction.x,
                entry.y - home.point.y - t * home.direction.y,
            ];
            within("stage x", stage[0], self.limits.stage_mm[0])?;
            within("stage y", stage[1], self.limits.stage_mm[1])?;
            within("slide", t, self.limits.slide_mm)?;
            return Ok((
                Joints {
                    stage_mm: stage,
                    ..joints
                },
                t,
            ));
        }
        Err(last)
    }
}

/// The axes a robot can take about one entry point: per azimuth (the direction the drill
/// leans towards, about the arch frame's z axis), the largest tilt from straight along the
/// jaw's long axis that the joints reach.
#[derive(Debug, Clone, PartialEq)]
pub struct Workspace {
    /// The entry the axes pass through (arch frame, mm).
    pub entry: Point3<f64>,
    /// Azimuths sampled (rad) and the largest tilt reached at each (rad).
    pub tilt_by_azimuth: Vec<(f64, f64)>,
    /// The smallest of them: every axis in this cone is reachable.
    pub cone_rad: f64,
}

impl Robot {
    /// The reachable workspace about `entry`: along `down` (the drilling direction straight into
    /// the jaw, unit) tilted towards each of `azimuths` evenly spaced directions, the largest
    /// tilt (to 0.01°, up to 60°) whose axis the joints reach through `entry`.
    pub fn workspace(
        &self,
        entry: &Point3<f64>,
        down: &Unit<Vector3<f64>>,
        azimuths: usize,
    ) -> Workspace {
        // Two directions across `down`, so that azimuth 0 leans towards +x where it can.
        let across = Unit::new_normalize(
            (Vector3::x() - down.into_inner() * down.x)
                .try_normalize(1e-9)
                .unwrap_or_else(Vector3::y),
        );
        let third = down.cross(&across);
        let reach = |tilt: f64, azimuth: f64| {
            let lean = across.into_inner() * azimuth.cos() + third * azimuth.sin();
            let d = Unit::new_normalize(down.into_inner() * tilt.cos() + lean * tilt.sin());
            self.inverse(entry, &d).is_ok()
        };
        let tilt_by_azimuth: Vec<(f64, f64)> = (0..azimuths.max(1))
            .map(|k| {
                let azimuth = std::f64::consts::TAU * k as f64 / azimuths.max(1) as f64;
                if !reach(0.0, azimuth) {
                    return (azimuth, 0.0);
                }
                let (mut lo, mut hi) = (0.0, 60f64.to_radians());
                if reach(hi, azimuth) {
                    return (azimuth, hi);
                }
                while hi - lo > 0.01f64.to_radians() {
                    let mid = 0.5 * (lo + hi);
                    if reach(mid, azimuth) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                (azimuth, lo)
            })
            .collect();
        let cone_rad = tilt_by_azimuth
            .iter()
            .map(|(_, t)| *t)
            .fold(f64::INFINITY, f64::min);
        Workspace {
            entry: *entry,
            tilt_by_azimuth,
            cone_rad,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A robot of plausible size: the linkage's frame 40 mm, drill pointing down near the
    /// middle of the crank's range, ±30° of roll, 60 × 40 mm of stage.
    pub(crate) fn robot() -> Robot {
        Robot {
            four_bar: FourBar {
                ground_mm: 40.0,
                crank_mm: 20.0,
                coupler_mm: 45.0,
                rocker_mm: 30.0,
                branch: 1,
            },
            tool: Tool {
                along_mm: 25.0,
                offset_mm: 3.0,
                angle_rad: 0.2,
            },
            t_arch_robot_home: Isometry3::translation(-20.0, 10.0, 60.0),
            drive: crate::robot::drive::tests::drive(),
            limits: Limits {
                // The rocker turns back near 20° and 225° of crank: 34° to 149° is one way.
                crank_rad: [0.6, 2.6],
                roll_rad: [-0.5, 0.5],
                stage_mm: [[-40.0, 40.0], [-30.0, 30.0]],
                slide_mm: [0.0, 120.0],
                min_transmission_rad: 25f64.to_radians(),
            },
        }
    }

    /// splitmix64 in [0, 1).
    fn uniform(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Random joints within the limits, carried forward to an axis and an entry on it, are
    /// found again by the inverse: the joints to 1e-9, the axis through the entry to 1e-9 mm.
    #[test]
    fn forward_and_inverse_agree_on_random_reachable_axes() {
        let r = robot();
        let mut state = 7u64;
        let mut tried = 0;
        for _ in 0..2000 {
            let pick = |range: [f64; 2], s: &mut u64| range[0] + (range[1] - range[0]) * uniform(s);
            let joints = Joints {
                stage_mm: [
                    pick(r.limits.stage_mm[0], &mut state),
                    pick(r.limits.stage_mm[1], &mut state),
                ],
                crank_rad: pick(r.limits.crank_rad, &mut state),
                roll_rad: pick(r.limits.roll_rad, &mut state),
            };
            let slide = pick(r.limits.slide_mm, &mut state);
            let Ok(axis) = r.forward(&joints) else {
                continue;
            };
            if axis.direction.z.abs() < 0.2 {
                continue;
            }
            let entry = axis.point + axis.direction.into_inner() * slide;
            let (back, t) = r.inverse(&entry, &axis.direction).expect("reachable");
            tried += 1;
            assert!(
                (back.crank_rad - joints.crank_rad).abs() < 1e-9,
                "{back:?} {joints:?}"
            );
            assert!((back.roll_rad - joints.roll_rad).abs() < 1e-9);
            for k in 0..2 {
                assert!((back.stage_mm[k] - joints.stage_mm[k]).abs() < 1e-9);
            }
            assert!((t - slide).abs() < 1e-9);
            let again = r.forward(&back).expect("forward");
            assert!(again.distance(&entry) < 1e-9);
            assert!(again.direction.dot(&axis.direction) > 1.0 - 1e-15);
        }
        assert!(tried > 1000, "{tried} reachable of 2000");
    }

    /// The workspace about an entry straight under the mid-range axis: every tilt it reports
    /// is reached and a hundredth of a degree more is not (unless at the 60° cap), and the
    /// cone is the smallest of them.
    #[test]
    fn the_workspace_is_the_edge_of_the_reachable_tilts() {
        let r = robot();
        let mid = r
            .forward(&Joints {
                stage_mm: [0.0, 0.0],
                crank_rad: 1.6,
                roll_rad: 0.0,
            })
            .expect("forward");
        let entry = mid.point + mid.direction.into_inner() * 60.0;
        let w = r.workspace(&entry, &mid.direction, 12);
        assert!(w.cone_rad > 5f64.to_radians(), "{w:?}");
        for &(azimuth, tilt) in &w.tilt_by_azimuth {
            assert!(tilt >= w.cone_rad);
            let lean = |t: f64| {
                let down = mid.direction.into_inner();
                let across = (Vector3::x() - down * down.x).normalize();
                let third = down.cross(&across);
                Unit::new_normalize(
                    down * t.cos() + (across * azimuth.cos() + third * azimuth.sin()) * t.sin(),
                )
            };
            assert!(r.inverse(&entry, &lean(tilt)).is_ok());
            if tilt < 60f64.to_radians() {
                assert!(r
                    .inverse(&entry, &lean(tilt + 0.02f64.to_radians()))
                    .is_err());
            }
        }
    }

    /// An axis whose roll is out of range, or that asks the crank past its limit, is refused
    /// with the joint named.
    #[test]
    fn unreachable_axes_name_the_joint() {
        let r = robot();
        let entry = Point3::new(0.0, 0.0, 0.0);
        let sideways = Unit::new_normalize(Vector3::new(0.0, 1.0, -0.3));
        let e = r
            .inverse(&entry, &sideways)
            .expect_err("roll beyond 0.5 rad");
        assert!(matches!(e, Unreachable::Limit("roll", _, _)), "{e}");
        let flat = Unit::new_normalize(Vector3::new(1.0, 0.0, -0.01));
        assert!(r.inverse(&entry, &flat).is_err());
    }
}
