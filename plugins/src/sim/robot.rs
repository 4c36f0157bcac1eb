//! The simulated implant robot: a true robot drawn about the nominal description (bars, tool,
//! mounting and the crank encoder's zero a little off, the drive's lever and spacing not quite
//! as drawn), step motors whose counters are what the controller reports while the rods lose a
//! step now and then and lag by the worm gears' backlash, quantised encoders, a rocker that
//! bends a little under the drill's weight (which no encoder sees), a stage with a screw-pitch
//! error and backlash, and a dentist's hand on the slide that follows the depth cue. Faults can
//! be switched on for the safety tests: a slipping coupling, a frozen encoder, a link that goes
//! silent. The true axis is kept as ground truth.

use arch3d_engine::device::{DepthCue, ImplantRobot, RobotStatus, RobotTarget};
use arch3d_engine::robot::{Axis, Joints, Robot, RobotFile};
use arch3d_engine::{Error, Result};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::rng::Rng;

/// The robot's errors, each the standard deviation of a draw or a fixed size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotErrors {
    /// Crank, coupler and rocker lengths against the drawing (σ, mm; the ground bar is the
    /// machined reference and exact).
    pub bar_mm: f64,
    /// The drill axis's place on the rocker (σ of along and offset, mm).
    pub tool_mm: f64,
    /// The drill axis's angle on the rocker (σ, rad).
    pub tool_rad: f64,
    /// The robot's seat on the stage (σ of each rotation, rad).
    pub mount_rad: f64,
    /// The same, each translation (σ, mm).
    pub mount_mm: f64,
    /// The crank encoder's zero (σ, rad).
    pub crank_zero_rad: f64,
    /// Lever, spacing and rod pitch of the drive (relative σ).
    pub drive_relative: f64,
    /// Dead band of each worm gear at the rod (mm).
    pub backlash_mm: f64,
    /// Chance that any one rod step is lost.
    pub lost_step_rate: f64,
    /// Bending of the rocker under the drill's weight at its worst (rad): the rocker turns by
    /// this times the cosine of the drill's angle from horizontal.
    pub compliance_rad: f64,
    /// The stage's screw-pitch error left after its calibration (relative, both axes).
    pub stage_scale: f64,
    /// The stage's backlash (mm).
    pub stage_backlash_mm: f64,
}

impl Default for RobotErrors {
    /// A robot built to ordinary machining tolerances: bars ±0.1 mm, the tool ±0.2 mm and
    /// 0.3°, the seat ±0.3° and ±0.5 mm, the crank zero 0.2° off, the drive 1 %, 0.02 mm of
    /// backlash, one step in 5000 lost, 0.02° of rocker bending, the stage 1e-4 off in pitch
    /// with 0.01 mm of backlash.
    fn default() -> Self {
        Self {
            bar_mm: 0.1,
            tool_mm: 0.2,
            tool_rad: 0.3f64.to_radians(),
            mount_rad: 0.3f64.to_radians(),
            mount_mm: 0.5,
            crank_zero_rad: 0.2f64.to_radians(),
            drive_relative: 0.01,
            backlash_mm: 0.02,
            lost_step_rate: 2e-4,
            compliance_rad: 0.02f64.to_radians(),
            stage_scale: 1e-4,
            stage_backlash_mm: 0.01,
        }
    }
}

impl RobotErrors {
    /// A perfect robot (encoders still quantised).
    pub fn none() -> Self {
        Self {
            bar_mm: 0.0,
            tool_mm: 0.0,
            tool_rad: 0.0,
            mount_rad: 0.0,
            mount_mm: 0.0,
            crank_zero_rad: 0.0,
            drive_relative: 0.0,
            backlash_mm: 0.0,
            lost_step_rate: 0.0,
            compliance_rad: 0.0,
            stage_scale: 0.0,
            stage_backlash_mm: 0.0,
        }
    }
}

/// Faults the safety tests switch on.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotFaults {
    /// Share of each rod step that slips at the coupling (0: none): a following error.
    pub slip: f64,
    /// An encoder that stops counting (crank, roll).
    pub frozen_encoder: [bool; 2],
    /// After this many status polls the link goes silent.
    pub link_lost_after: Option<usize>,
}

/// The nominal robot the simulator builds on: a 40 mm frame, 20 / 45 / 30 mm crank, coupler
/// and rocker, the drill 25 mm along the rocker at 11.5° to it; seated so that at mid-range
/// (crank 1.6 rad, no roll) the drill points straight down through (0, 20, 0) of the lower
/// arch's frame with the slide at 60 mm; ±40 × ±30 mm of stage, ±30° of roll, a 0.25 µm rod
/// step, 16 384-count encoders, a 2.5 µm stage step.
pub fn nominal_robot_file() -> RobotFile {
    use arch3d_engine::formats::PoseRowMajor;
    use arch3d_engine::robot::file::{DriveJson, LimitsJson, ToolJson};
    use arch3d_engine::robot::FourBar;
    let mut file = RobotFile {
        format: "arch3d-robot/1".into(),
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
        t_arch_robot_home: PoseRowMajor::of(&Isometry3::identity()),
        limits: LimitsJson {
            crank_deg: [35.0, 148.0],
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
    };
    // Seat it: pitch about the robot's y axis until the mid-range drill points down, then
    // translate until it passes through the arch's middle 60 mm down the slide.
    let here = std::path::Path::new("nominal robot");
    if let Ok(robot) = file.robot(here) {
        let mid = Joints {
            stage_mm: [0.0, 0.0],
            crank_rad: 1.6,
            roll_rad: 0.0,
        };
        if let Ok(axis) = robot.forward(&mid) {
            let d = axis.direction.into_inner();
            let pitch = UnitQuaternion::rotation_between(&d, &-Vector3::z())
                .unwrap_or_else(UnitQuaternion::identity);
            let tip = pitch * (axis.point + d * 60.0);
            let seat = Isometry3::from_parts(
                Translation3::from(Vector3::new(0.0, 20.0, 0.0) - tip.coords),
                pitch,
            );
            file.t_arch_robot_home = PoseRowMajor::of(&seat);
        }
    }
    file
}

/// A draw of `nominal` with `errors`: the true robot.
pub fn true_robot(nominal: &Robot, errors: &RobotErrors, rng: &mut Rng) -> Robot {
    let mut r = *nominal;
    let mut n = |s: f64| s * rng.normal();
    r.four_bar.crank_mm += n(errors.bar_mm);
    r.four_bar.coupler_mm += n(errors.bar_mm);
    r.four_bar.rocker_mm += n(errors.bar_mm);
    r.tool.along_mm += n(errors.tool_mm);
    r.tool.offset_mm += n(errors.tool_mm);
    r.tool.angle_rad += n(errors.tool_rad);
    let w = Vector3::new(
        n(errors.mount_rad),
        n(errors.mount_rad),
        n(errors.mount_rad),
    );
    let t = Vector3::new(n(errors.mount_mm), n(errors.mount_mm), n(errors.mount_mm));
    r.t_arch_robot_home = Isometry3::from_parts(
        Translation3::from(r.t_arch_robot_home.translation.vector + t),
        r.t_arch_robot_home.rotation * UnitQuaternion::from_scaled_axis(w),
    );
    r.drive.encoder_zero_rad[0] += n(errors.crank_zero_rad);
    r.drive.lever_mm *= 1.0 + n(errors.drive_relative);
    r.drive.spacing_mm *= 1.0 + n(errors.drive_relative);
    r.drive.mm_per_step *= 1.0 + n(errors.drive_relative);
    r
}

/// A screw with backlash: the nut follows the motor; the carriage follows the nut within half
/// the dead band either side.
#[derive(Debug, Clone, Copy, Default)]
struct Screw {
    nut_mm: f64,
    carriage_mm: f64,
}

impl Screw {
    fn drive(&mut self, travel_mm: f64, backlash_mm: f64) {
        self.nut_mm += travel_mm;
        let half = backlash_mm / 2.0;
        self.carriage_mm = self
            .carriage_mm
            .clamp(self.nut_mm - half, self.nut_mm + half);
    }
}

/// Rod steps per status poll (1 mm of rod: a fast worm drive polled at 50 Hz).
const ROD_STEPS_PER_POLL: i64 = 4000;
/// Stage steps per status poll.
const STAGE_STEPS_PER_POLL: i64 = 2000;
/// How far the dentist's hand moves the slide a poll on Advance and on Near (mm).
const HAND_MM_PER_POLL: [f64; 2] = [0.25, 0.02];

/// The simulated robot.
pub struct SimRobot {
    truth: Robot,
    errors: RobotErrors,
    /// Safety-test faults.
    pub faults: RobotFaults,
    rng: Rng,
    rod_counter: [i64; 2],
    rod_target: [i64; 2],
    rods: [Screw; 2],
    stage_counter: [i64; 2],
    stage_target: [i64; 2],
    stage: [Screw; 2],
    frozen_counts: [i64; 2],
    slide_mm: f64,
    cue: DepthCue,
    polls: usize,
}

impl SimRobot {
    /// A robot drawn about `nominal` with `errors` from `seed`, at its rods' and stage's zero.
    pub fn new(nominal: &Robot, errors: RobotErrors, seed: u64) -> Self {
        let mut rng = Rng::stream(seed, &[0x20B07]);
        let truth = true_robot(nominal, &errors, &mut rng);
        let mut robot = Self {
            truth,
            errors,
            faults: RobotFaults::default(),
            rng,
            rod_counter: [0, 0],
            rod_target: [0, 0],
            rods: [Screw::default(); 2],
            stage_counter: [0, 0],
            stage_target: [0, 0],
            stage: [Screw::default(); 2],
            frozen_counts: [0, 0],
            slide_mm: 0.0,
            cue: DepthCue::Off,
            polls: 0,
        };
        robot.frozen_counts = robot.counts();
        robot
    }

    /// The true robot (geometry and drive).
    pub fn truth(&self) -> &Robot {
        &self.truth
    }

    /// The true crank and roll (rad), from where the rods are.
    fn true_angles(&self) -> (f64, f64) {
        let travel = [self.rods[0].carriage_mm, self.rods[1].carriage_mm];
        self.truth
            .drive
            .joint_angles(travel)
            .unwrap_or((f64::NAN, f64::NAN))
    }

    /// The true joints (stage from the carriages).
    pub fn true_joints(&self) -> Joints {
        let (crank_rad, roll_rad) = self.true_angles();
        Joints {
            stage_mm: [self.stage[0].carriage_mm, self.stage[1].carriage_mm],
            crank_rad,
            roll_rad,
        }
    }

    /// The drill's true axis (through the slide's zero), the rocker's bending included; None
    /// where the true linkage does not close.
    pub fn true_axis(&self) -> Option<Axis> {
        let joints = self.true_joints();
        let rigid = self.truth.forward(&joints).ok()?;
        let tilt = rigid.direction.z.abs().min(1.0);
        let bend = self.errors.compliance_rad * (1.0 - tilt * tilt).sqrt();
        // Turning the rocker by `bend` about D turns the slide point and the drill's direction
        // with it: in the rocker's frame, the point's (along, offset) rotate and the angle grows.
        let mut loaded = self.truth;
        let (s, c) = bend.sin_cos();
        let t = loaded.tool;
        loaded.tool.along_mm = t.along_mm * c - t.offset_mm * s;
        loaded.tool.offset_mm = t.along_mm * s + t.offset_mm * c;
        loaded.tool.angle_rad = t.angle_rad + bend;
        loaded.forward(&joints).ok()
    }

    /// Where the drill's tip truly is with the slide at its current reading.
    pub fn true_tip(&self) -> Option<Point3<f64>> {
        self.true_axis()
            .map(|a| a.point + a.direction.into_inner() * self.slide_mm)
    }

    /// Where an implant `length_mm` long truly goes when drilled to the slide's current
    /// reading: its entry and apex on the true axis (see [`arch3d_engine::guide::placed`]);
    /// None where the true linkage does not close.
    pub fn true_implant(&self, length_mm: f64) -> Option<(Point3<f64>, Point3<f64>)> {
        let axis = self.true_axis()?;
        Some(arch3d_engine::guide::placed(
            &axis.point,
            &axis.direction,
            self.slide_mm,
            length_mm,
        ))
    }

    /// Where the slide truly is (mm).
    pub fn slide_mm(&self) -> f64 {
        self.slide_mm
    }

    /// Sets the slide by hand (mm), as the dentist does for a calibration measurement.
    pub fn set_slide(&mut self, slide_mm: f64) {
        self.slide_mm = slide_mm;
    }

    /// The tip as the scanner measures a sphere on it: the truth and `noise_mm` of noise per
    /// axis.
    pub fn scanned_tip(&mut self, noise_mm: f64) -> Option<Point3<f64>> {
        let tip = self.true_tip()?;
        Some(tip + Vector3::new(self.rng.normal(), self.rng.normal(), self.rng.normal()) * noise_mm)
    }

    /// The encoders' counts at the true angles (an encoder reads whole counts).
    fn counts(&self) -> [i64; 2] {
        let (crank, roll) = self.true_angles();
        self.truth.drive.encoder_counts(crank, roll)
    }

    /// One poll's worth of motion.
    fn advance(&mut self) {
        for k in 0..2 {
            let to_go = self.rod_target[k] - self.rod_counter[k];
            let n = to_go.clamp(-ROD_STEPS_PER_POLL, ROD_STEPS_PER_POLL);
            if n != 0 {
                let lost = self
                    .rng
                    .poisson(self.errors.lost_step_rate * n.unsigned_abs() as f64)
                    as f64;
                let moved = n.unsigned_abs() as f64 - lost;
                let moved = moved * (1.0 - self.faults.slip);
                let travel = n.signum() as f64 * moved * self.truth.drive.mm_per_step;
                self.rods[k].drive(travel, self.errors.backlash_mm);
                self.rod_counter[k] += n;
            }
            let to_go = self.stage_target[k] - self.stage_counter[k];
            let n = to_go.clamp(-STAGE_STEPS_PER_POLL, STAGE_STEPS_PER_POLL);
            if n != 0 {
                let travel = n as f64
                    * self.truth.drive.stage_mm_per_step[k]
                    * (1.0 + self.errors.stage_scale);
                self.stage[k].drive(travel, self.errors.stage_backlash_mm);
                self.stage_counter[k] += n;
            }
        }
        let hand = match self.cue {
            DepthCue::Advance => HAND_MM_PER_POLL[0],
            DepthCue::Near => HAND_MM_PER_POLL[1],
            DepthCue::Off | DepthCue::Stop => 0.0,
        };
        self.slide_mm += hand;
    }
}

impl ImplantRobot for SimRobot {
    fn start_move(&mut self, target: RobotTarget) -> Result<()> {
        self.rod_target = target.rod_steps;
        self.stage_target = target.stage_steps;
        Ok(())
    }

    fn status(&mut self) -> Result<RobotStatus> {
        self.polls += 1;
        if self.faults.link_lost_after.is_some_and(|n| self.polls > n) {
            return Err(Error::Device(
                "simulated robot: no reply within 200 ms".into(),
            ));
        }
        self.advance();
        let mut counts = self.counts();
        for ((count, frozen), held) in counts
            .iter_mut()
            .zip(self.faults.frozen_encoder)
            .zip(self.frozen_counts)
        {
            if frozen {
                *count = held;
            }
        }
        self.frozen_counts = counts;
        Ok(RobotStatus {
            rod_steps: self.rod_counter,
            stage_steps: self.stage_counter,
            encoder_counts: counts,
            slide_um: (self.slide_mm * 1000.0).round() as i64,
            moving: self.rod_counter != self.rod_target || self.stage_counter != self.stage_target,
        })
    }

    fn stop(&mut self) -> Result<()> {
        self.rod_target = self.rod_counter;
        self.stage_target = self.stage_counter;
        Ok(())
    }

    fn set_depth_cue(&mut self, cue: DepthCue) -> Result<()> {
        self.cue = cue;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arch3d_engine::robot::{ControlOptions, Controller, LogEntry};

    fn nominal() -> Robot {
        nominal_robot_file()
            .robot(std::path::Path::new("nominal"))
            .expect("the nominal robot is valid")
    }

    fn target() -> Joints {
        Joints {
            stage_mm: [6.0, -4.0],
            crank_rad: 1.9,
            roll_rad: 0.25,
        }
    }

    /// The nominal robot points straight down through (0, 20, 0) at mid range.
    #[test]
    fn the_nominal_robot_is_seated_over_the_arch() {
        let r = nominal();
        let axis = r
            .forward(&Joints {
                stage_mm: [0.0, 0.0],
                crank_rad: 1.6,
                roll_rad: 0.0,
            })
            .expect("forward");
        assert!(axis.direction.z < -1.0 + 1e-12);
        assert!(axis.distance(&Point3::new(0.0, 20.0, 0.0)) < 1e-9);
    }

    /// With every error on (backlash, lost steps, a 1 % drive, a crank zero off), the loop
    /// lands the encoders on the goal's counts and the stage on its steps; the true crank and
    /// roll are then within a count of the goal, as the true encoder zero sees it (half a count
    /// for the goal's rounding to a count, half for where in its count the encoder sits).
    #[test]
    fn the_closed_loop_lands_on_the_encoders_counts() {
        let model = nominal();
        for seed in 0..6 {
            let mut sim = SimRobot::new(&model, RobotErrors::default(), seed);
            let truth = *sim.truth();
            let mut c = Controller::new(&mut sim, model, ControlOptions::default());
            for goal in [
                target(),
                Joints {
                    crank_rad: 1.2,
                    roll_rad: -0.3,
                    ..target()
                },
                target(),
            ] {
                c.move_to(&goal).expect("moved");
            }
            drop(c);
            let at = sim.true_joints();
            let count = model.drive.encoder_rad_per_count() + 1e-9;
            let zero_shift = truth.drive.encoder_zero_rad[0] - model.drive.encoder_zero_rad[0];
            assert!(
                (at.crank_rad - target().crank_rad - zero_shift).abs() <= count,
                "{at:?}"
            );
            assert!((at.roll_rad - target().roll_rad).abs() <= count, "{at:?}");
            // The stage: its pitch error (1e-4 of 6 mm) and half its backlash, from below.
            assert!((at.stage_mm[0] - 6.0).abs() < 6.0 * 1e-4 + 0.006, "{at:?}");
        }
    }

    fn failure(faults: RobotFaults) -> (String, Vec<LogEntry>, SimRobot) {
        let model = nominal();
        let mut sim = SimRobot::new(&model, RobotErrors::default(), 3);
        sim.faults = faults;
        let mut c = Controller::new(&mut sim, model, ControlOptions::default());
        let e = c.move_to(&target()).expect_err("stopped");
        let log = c.log.clone();
        drop(c);
        (e.to_string(), log, sim)
    }

    fn stopped(sim: &SimRobot) -> bool {
        sim.rod_target == sim.rod_counter && sim.stage_target == sim.stage_counter
    }

    /// A slipping coupling, a frozen encoder and a silent link each stop the robot, say why,
    /// and leave the stop in the log.
    #[test]
    fn faults_stop_the_robot() {
        let (e, log, sim) = failure(RobotFaults {
            slip: 0.5,
            ..Default::default()
        });
        assert!(e.contains("following error on the crank"), "{e}");
        assert!(stopped(&sim));
        assert!(matches!(log.last(), Some(LogEntry::Stop { .. })));
        let (e, _, sim) = failure(RobotFaults {
            frozen_encoder: [false, true],
            ..Default::default()
        });
        assert!(e.contains("roll encoder stopped counting"), "{e}");
        assert!(stopped(&sim));
        let (e, log, sim) = failure(RobotFaults {
            link_lost_after: Some(3),
            ..Default::default()
        });
        assert!(e.contains("connection to the robot lost"), "{e}");
        assert!(stopped(&sim));
        assert!(
            matches!(log.last(), Some(LogEntry::Stop { reason }) if reason.contains("robot stopped"))
        );
    }

    /// Whatever the worm gears' backlash (none, the drawing's 0.02 mm, 0.045 mm), the loop
    /// settles on 30 random goals in a row: the compensation learns the dead band.
    #[test]
    fn the_loop_settles_whatever_the_backlash() {
        let model = nominal();
        let l = model.limits;
        let mut rng = Rng::new(9);
        for backlash_mm in [0.0, 0.02, 0.045] {
            let errors = RobotErrors {
                backlash_mm,
                ..RobotErrors::default()
            };
            let mut sim = SimRobot::new(&model, errors, 8);
            let mut c = Controller::new(&mut sim, model, ControlOptions::default());
            for _ in 0..30 {
                let goal = Joints {
                    stage_mm: [
                        rng.range(l.stage_mm[0][0], l.stage_mm[0][1]),
                        rng.range(l.stage_mm[1][0], l.stage_mm[1][1]),
                    ],
                    crank_rad: rng.range(l.crank_rad[0], l.crank_rad[1]),
                    roll_rad: rng.range(l.roll_rad[0], l.roll_rad[1]),
                };
                c.move_to(&goal)
                    .unwrap_or_else(|e| panic!("{backlash_mm} mm: {e}"));
            }
        }
    }

    /// A goal at the stage's lower end, reached from above, is approached from the end of the
    /// travel rather than from beyond it.
    #[test]
    fn a_goal_at_the_end_of_the_stage_is_approached_from_the_end() {
        let model = nominal();
        let mut sim = SimRobot::new(&model, RobotErrors::default(), 5);
        let mut c = Controller::new(&mut sim, model, ControlOptions::default());
        let at = c
            .move_to(&Joints {
                stage_mm: [-39.9, 29.95],
                ..target()
            })
            .expect("moved");
        assert!((at.stage_mm[0] + 39.9).abs() < 1e-9, "{at:?}");
    }

    /// A target outside the ranges is refused before any command is sent.
    #[test]
    fn targets_outside_the_ranges_send_nothing() {
        let model = nominal();
        let mut sim = SimRobot::new(&model, RobotErrors::default(), 1);
        let mut c = Controller::new(&mut sim, model, ControlOptions::default());
        let e = c
            .move_to(&Joints {
                roll_rad: 0.6,
                ..target()
            })
            .expect_err("refused");
        assert!(e.to_string().contains("roll"), "{e}");
        assert!(c.log.is_empty());
    }

    /// Depth guidance brings the hand to the planned depth: Advance, Near, Stop in that order,
    /// the slide at rest within one Near stride (0.02 mm) past the depth.
    #[test]
    fn depth_guidance_stops_the_slide_at_the_planned_depth() {
        let model = nominal();
        let mut sim = SimRobot::new(&model, RobotErrors::default(), 2);
        let mut c = Controller::new(&mut sim, model, ControlOptions::default());
        let at = c.move_to(&target()).expect("moved");
        let hold = model.drive.encoder_counts(at.crank_rad, at.roll_rad);
        let mut shown = Vec::new();
        let depth = c
            .guide_depth(71.3, hold, &mut |p| {
                if shown.last() != Some(&p.cue) {
                    shown.push(p.cue)
                }
            })
            .expect("guided");
        assert_eq!(shown, [DepthCue::Advance, DepthCue::Near, DepthCue::Stop]);
        assert!((0.0..=0.02 + 1e-9).contains(&(depth - 71.3)), "{depth}");
    }
}
