//! `arch3d-robot/1`: the implant robot's description (every dimension a parameter), read,
//! checked and turned into a [`Robot`]. Angles in the file are degrees.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::drive::Drive;
use super::fourbar::{wrap, FourBar};
use super::kinematics::{Limits, Robot, Tool};
use crate::formats::{self, PoseRowMajor, Versioned};
use crate::{Error, Result};

/// Where the drill's axis sits on the rocker, as the file gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ToolJson {
    /// Distance from the rocker's ground pivot along the rocker to the slide (mm).
    pub along_mm: f64,
    /// Offset of the axis from the rocker's line, to its left (mm).
    pub offset_mm: f64,
    /// Angle of the axis from the rocker's direction (degrees).
    pub angle_deg: f64,
}

/// Joint ranges and margins, as the file gives them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LimitsJson {
    /// Crank angle range (degrees): one over which the rocker moves one way.
    pub crank_deg: [f64; 2],
    /// Roll range (degrees).
    pub roll_deg: [f64; 2],
    /// Stage travel, x and y, [min, max] each (mm).
    pub stage_mm: [[f64; 2]; 2],
    /// Slide travel along the drill axis (mm).
    pub slide_mm: [f64; 2],
    /// The least transmission angle kept from a dead centre (degrees).
    pub min_transmission_deg: f64,
}

/// The drive, as the file gives it (see [`Drive`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriveJson {
    /// Rod travel per motor step (mm).
    pub mm_per_step: f64,
    /// The rods' lever on the crank (mm).
    pub lever_mm: f64,
    /// Distance between the rods across the roll axis (mm).
    pub spacing_mm: f64,
    /// Crank angle with both rods at zero (degrees).
    pub crank_home_deg: f64,
    /// Encoder counts per turn.
    pub encoder_counts_per_turn: u32,
    /// The slider stage's travel per motor step, x and y (mm).
    pub stage_mm_per_step: [f64; 2],
    /// Crank and roll angles at encoder count zero (degrees; 0 when absent).
    #[serde(default)]
    pub encoder_zero_deg: [f64; 2],
}

/// `arch3d-robot/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotFile {
    /// `arch3d-robot/1`.
    pub format: String,
    /// The four-bar linkage.
    pub four_bar: FourBar,
    /// The drill axis on the rocker.
    pub tool: ToolJson,
    /// `T_arch_robot` with the stage at (0, 0).
    pub t_arch_robot_home: PoseRowMajor,
    /// Joint ranges and margins.
    pub limits: LimitsJson,
    /// The motors, rods and encoders.
    pub drive: DriveJson,
}

impl Versioned for RobotFile {
    const FORMAT: &'static str = "arch3d-robot/1";
}

/// Crank angles sampled over the range when a file is checked.
const CHECK_SAMPLES: usize = 2000;

impl RobotFile {
    /// Reads and checks the file at `path`.
    pub fn load(path: &Path) -> Result<Self> {
        let file: Self = formats::read(path)?;
        file.robot(path)?;
        Ok(file)
    }

    /// Reads the file at `path` and gives the robot it describes (checked once, as
    /// [`RobotFile::robot`] checks it).
    pub fn load_robot(path: &Path) -> Result<Robot> {
        let file: Self = formats::read(path)?;
        file.robot(path)
    }

    /// The file that describes `robot` (angles in degrees).
    pub fn of(robot: &Robot) -> Self {
        let (d, l) = (&robot.drive, &robot.limits);
        Self {
            format: Self::FORMAT.into(),
            four_bar: robot.four_bar,
            tool: ToolJson {
                along_mm: robot.tool.along_mm,
                offset_mm: robot.tool.offset_mm,
                angle_deg: robot.tool.angle_rad.to_degrees(),
            },
            t_arch_robot_home: PoseRowMajor::of(&robot.t_arch_robot_home),
            limits: LimitsJson {
                crank_deg: l.crank_rad.map(f64::to_degrees),
                roll_deg: l.roll_rad.map(f64::to_degrees),
                stage_mm: l.stage_mm,
                slide_mm: l.slide_mm,
                min_transmission_deg: l.min_transmission_rad.to_degrees(),
            },
            drive: DriveJson {
                mm_per_step: d.mm_per_step,
                lever_mm: d.lever_mm,
                spacing_mm: d.spacing_mm,
                crank_home_deg: d.crank_home_rad.to_degrees(),
                encoder_counts_per_turn: d.encoder_counts_per_turn,
                stage_mm_per_step: d.stage_mm_per_step,
                encoder_zero_deg: d.encoder_zero_rad.map(f64::to_degrees),
            },
        }
    }

    /// The robot this file describes; errors name `path` and the field at fault: bars that
    /// are not positive, a branch other than ±1, ranges upside down, a linkage that cannot
    /// close or comes within the transmission margin of a dead centre somewhere over the crank
    /// range, or a rocker that turns back inside it.
    pub fn robot(&self, path: &Path) -> Result<Robot> {
        let bad = |field: &str, message: String| Error::invalid(path, field, message);
        let f = &self.four_bar;
        for (name, v) in [
            ("four_bar.ground_mm", f.ground_mm),
            ("four_bar.crank_mm", f.crank_mm),
            ("four_bar.coupler_mm", f.coupler_mm),
            ("four_bar.rocker_mm", f.rocker_mm),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(bad(name, format!("{v}: a bar's length must be positive")));
            }
        }
        if f.branch != 1 && f.branch != -1 {
            return Err(bad("four_bar.branch", format!("{}: +1 or -1", f.branch)));
        }
        let l = &self.limits;
        let ranges = [
            ("limits.crank_deg", l.crank_deg),
            ("limits.roll_deg", l.roll_deg),
            ("limits.stage_mm[0]", l.stage_mm[0]),
            ("limits.stage_mm[1]", l.stage_mm[1]),
            ("limits.slide_mm", l.slide_mm),
        ];
        for (name, [lo, hi]) in ranges {
            if !(lo < hi && lo.is_finite() && hi.is_finite()) {
                return Err(bad(name, format!("[{lo}, {hi}] is not a range")));
            }
        }
        if !(l.min_transmission_deg >= 0.0 && l.min_transmission_deg < 90.0) {
            return Err(bad(
                "limits.min_transmission_deg",
                format!("{}: between 0 and 90", l.min_transmission_deg),
            ));
        }
        let dj = &self.drive;
        for (name, v) in [
            ("drive.mm_per_step", dj.mm_per_step),
            ("drive.lever_mm", dj.lever_mm),
            ("drive.spacing_mm", dj.spacing_mm),
            ("drive.stage_mm_per_step[0]", dj.stage_mm_per_step[0]),
            ("drive.stage_mm_per_step[1]", dj.stage_mm_per_step[1]),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(bad(name, format!("{v}: must be positive")));
            }
        }
        if dj.encoder_counts_per_turn == 0 {
            return Err(bad(
                "drive.encoder_counts_per_turn",
                "0: must be positive".into(),
            ));
        }
        let drive = Drive {
            mm_per_step: dj.mm_per_step,
            lever_mm: dj.lever_mm,
            spacing_mm: dj.spacing_mm,
            crank_home_rad: dj.crank_home_deg.to_radians(),
            encoder_counts_per_turn: dj.encoder_counts_per_turn,
            stage_mm_per_step: dj.stage_mm_per_step,
            encoder_zero_rad: dj.encoder_zero_deg.map(f64::to_radians),
        };
        let t_arch_robot_home = self
            .t_arch_robot_home
            .to_isometry()
            .map_err(|m| bad("t_arch_robot_home", m))?;
        let margin = l.min_transmission_deg.to_radians();
        let [lo, hi] = l.crank_deg.map(f64::to_radians);
        // The rocker's direction of motion over the first step; any step against it is a turn.
        let (mut psi_before, mut direction) = (None, 0.0f64);
        for k in 0..=CHECK_SAMPLES {
            let theta = lo + (hi - lo) * k as f64 / CHECK_SAMPLES as f64;
            let psi = f.checked_rocker_angle(theta, margin).map_err(|fault| {
                bad(
                    "four_bar",
                    format!("at a crank angle of {:.2}°: {fault}", theta.to_degrees()),
                )
            })?;
            if let Some(before) = psi_before {
                let step = wrap(psi - before);
                if direction == 0.0 {
                    direction = step.signum();
                } else if step * direction <= 0.0 {
                    return Err(bad(
                        "limits.crank_deg",
                        format!(
                            "the rocker turns back at a crank angle of {:.2}°: the range must be one the rocker moves one way over",
                            theta.to_degrees()
                        ),
                    ));
                }
            }
            psi_before = Some(psi);
        }
        // The rods must reach every crank and roll in range (both ends of each suffice: the
        // travel is monotonic in each within a quarter turn of home).
        for crank in l.crank_deg {
            for roll in l.roll_deg {
                let (c, r) = (crank.to_radians(), roll.to_radians());
                let reach = (c - drive.crank_home_rad).abs() < std::f64::consts::FRAC_PI_2
                    && r.abs() < std::f64::consts::FRAC_PI_2;
                if !reach {
                    return Err(bad(
                        "drive.crank_home_deg",
                        format!("the rods cannot reach crank {crank}° and roll {roll}° (a quarter turn from home at most)"),
                    ));
                }
            }
        }
        Ok(Robot {
            four_bar: *f,
            tool: Tool {
                along_mm: self.tool.along_mm,
                offset_mm: self.tool.offset_mm,
                angle_rad: self.tool.angle_deg.to_radians(),
            },
            t_arch_robot_home,
            drive,
            limits: Limits {
                crank_rad: [lo, hi],
                roll_rad: l.roll_deg.map(f64::to_radians),
                stage_mm: l.stage_mm,
                slide_mm: l.slide_mm,
                min_transmission_rad: margin,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file() -> RobotFile {
        RobotFile {
            format: RobotFile::FORMAT.into(),
            four_bar: FourBar {
                ground_mm: 40.0,
                crank_mm: 20.0,
                coupler_mm: 45.0,
                rocker_mm: 30.0,
                branch: 1,
            },
            tool: ToolJson {
                along_mm: 25.0,
                offset_mm: 3.0,
                angle_deg: 11.5,
            },
            t_arch_robot_home: PoseRowMajor::of(&nalgebra::Isometry3::translation(
                -20.0, 10.0, 60.0,
            )),
            limits: LimitsJson {
                crank_deg: [35.0, 150.0],
                roll_deg: [-30.0, 30.0],
                stage_mm: [[-40.0, 40.0], [-30.0, 30.0]],
                slide_mm: [0.0, 120.0],
                min_transmission_deg: 25.0,
            },
            drive: DriveJson {
                mm_per_step: 0.00025,
                lever_mm: 15.0,
                spacing_mm: 24.0,
                crank_home_deg: 90.0,
                encoder_counts_per_turn: 16384,
                stage_mm_per_step: [0.0025, 0.0025],
                encoder_zero_deg: [0.0, 0.0],
            },
        }
    }

    /// A good file round-trips and makes a robot; a linkage that cannot close, a range over
    /// a rocker's turning point and a zero bar are refused naming the field.
    #[test]
    fn a_robot_file_is_checked_field_by_field() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("robot.json");
        formats::write(&path, &file()).expect("write");
        let back = RobotFile::load(&path).expect("load");
        assert_eq!(back, file());
        let robot = back.robot(&path).expect("robot");
        let again = RobotFile::of(&robot).robot(&path).expect("robot again");
        assert!((again.tool.angle_rad - robot.tool.angle_rad).abs() < 1e-15);
        assert_eq!(again.four_bar, robot.four_bar);
        let refused = |f: RobotFile| {
            let e = f.robot(&path).expect_err("refused");
            e.to_string()
        };
        let mut long = file();
        long.four_bar.coupler_mm = 100.0;
        let e = refused(long);
        assert!(
            e.contains("robot.json") && e.contains("four_bar") && e.contains("cannot close"),
            "{e}"
        );
        let mut turning = file();
        turning.limits.crank_deg = [35.0, 260.0];
        let e = refused(turning);
        assert!(
            e.contains("limits.crank_deg") && e.contains("turns back"),
            "{e}"
        );
        let mut zero = file();
        zero.four_bar.crank_mm = 0.0;
        assert!(refused(zero).contains("four_bar.crank_mm"));
        let mut far = file();
        far.drive.crank_home_deg = -10.0;
        assert!(refused(far).contains("drive.crank_home_deg"));
        let mut tight = file();
        tight.limits.crank_deg = [5.0, 150.0];
        let e = refused(tight);
        assert!(e.contains("dead centre"), "{e}");
    }
}
