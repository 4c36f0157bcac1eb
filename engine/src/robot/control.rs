//! Control of the implant robot: joint targets to step commands, a closed loop on the encoders
//! and backlash compensation (each rod's dead band taken up on a reversal, its size learnt from
//! what the encoders saw the reversals do), the stage approached always from below (it has no
//! encoder, so its backlash is taken up the same way every time), depth guidance for the manual
//! slide, and the safety rules — no command outside the joints' ranges, a stop on a following
//! error, on an encoder that stops counting, on a lost connection and on a robot pushed off its
//! pose while the dentist drills. Every command and reading goes into the log.

use serde::{Deserialize, Serialize};

use super::kinematics::{Joints, Robot};
use crate::device::{DepthCue, ImplantRobot, RobotStatus, RobotTarget};
use crate::{Error, Result};

/// How the loop runs and when it stops the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOptions {
    /// Most corrective moves after the first before a move is given up.
    pub max_corrections: usize,
    /// Largest difference between the encoders and where the steps sent should have put the
    /// joints, beyond the backlash (rad) …
    pub following_error_rad: f64,
    /// … and beyond this share of the move (the drive's lever and pitch are known to a few
    /// per cent until the loop closes): more is a following error.
    pub following_error_share: f64,
    /// Most polls one move may take.
    pub max_polls: usize,
    /// The stage's last stretch is always travelled upwards by at least this many steps.
    pub stage_approach_steps: i64,
    /// The largest worm-gear backlash tolerated, steps: the following-error check allows it,
    /// and the learnt estimate stays under it.
    pub max_backlash_steps: i64,
    /// The rods' backlash assumed before a reversal has measured it, steps.
    pub backlash_guess_steps: i64,
    /// The depth cue turns to Near this far from the planned depth (mm).
    pub near_depth_mm: f64,
    /// While the dentist drills, an encoder moving by more than this many counts from the
    /// pose means the robot was pushed off it.
    pub pose_hold_counts: i64,
    /// Depth guidance ends when the slide has not moved for this many polls after Stop.
    pub settle_polls: usize,
}

impl Default for ControlOptions {
    /// Sixteen corrections; a following error at 0.5° and 5 % of the move (the backlash alone is
    /// 0.08°, a lost step 1e-5 rad, a drive 1 % off 0.4° over a 40° move: beyond that it is a
    /// jam or a slipped coupling, not the drive's own errors); 20 000 polls; a 1 mm stage
    /// approach (five times its backlash); 0.05 mm of rod backlash tolerated, 0.02 mm assumed
    /// until measured (the drawing's worm); Near at 1 mm; the pose held to 2 counts; 5 polls
    /// to settle.
    fn default() -> Self {
        Self {
            max_corrections: 16,
            following_error_rad: 0.5f64.to_radians(),
            following_error_share: 0.05,
            max_polls: 20_000,
            stage_approach_steps: 400,
            max_backlash_steps: 200,
            backlash_guess_steps: 80,
            near_depth_mm: 1.0,
            pose_hold_counts: 2,
            settle_polls: 5,
        }
    }
}

/// One line of the control log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum LogEntry {
    /// A move sent.
    Command {
        /// Rod motors' target counters.
        rod_steps: [i64; 2],
        /// Stage's target counters.
        stage_steps: [i64; 2],
    },
    /// A status read.
    Reading {
        /// Rod motors' counters.
        rod_steps: [i64; 2],
        /// Stage's counters.
        stage_steps: [i64; 2],
        /// Crank and roll encoders.
        encoder_counts: [i64; 2],
        /// Slide reading (µm).
        slide_um: i64,
        /// Whether a move was under way.
        moving: bool,
    },
    /// A depth cue shown.
    Cue {
        /// Which.
        cue: DepthCue,
        /// Distance to go when it was shown (mm).
        to_go_mm: f64,
    },
    /// The robot stopped by the controller.
    Stop {
        /// Why.
        reason: String,
    },
}

/// Where depth guidance stands, for a display.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthProgress {
    /// Slide reading (mm).
    pub slide_mm: f64,
    /// Distance to the planned depth (mm; negative past it).
    pub to_go_mm: f64,
    /// The cue shown.
    pub cue: DepthCue,
}

/// Drives one robot through its device, with a model (the calibrated robot) and a log.
pub struct Controller<'a> {
    device: &'a mut dyn ImplantRobot,
    robot: Robot,
    options: ControlOptions,
    /// Every command, reading, cue and stop, in order.
    pub log: Vec<LogEntry>,
    /// Each rod's last direction of travel (−1, 0 before any, +1).
    rod_direction: [i64; 2],
    /// Each rod's backlash as learnt so far (steps).
    backlash_steps: [f64; 2],
}

impl<'a> Controller<'a> {
    /// A controller of `device` modelled by `robot`.
    pub fn new(device: &'a mut dyn ImplantRobot, robot: Robot, options: ControlOptions) -> Self {
        Self {
            device,
            robot,
            options,
            log: Vec::new(),
            rod_direction: [0, 0],
            backlash_steps: [options.backlash_guess_steps as f64; 2],
        }
    }

    /// Stops the robot, logs why and returns the error to give back.
    fn halt(&mut self, reason: String) -> Error {
        let stopped = self.device.stop();
        let reason = match stopped {
            Ok(()) => format!("{reason}; robot stopped"),
            Err(e) => format!("{reason}; the stop was not acknowledged ({e})"),
        };
        self.log.push(LogEntry::Stop {
            reason: reason.clone(),
        });
        Error::Device(reason)
    }

    /// Reads the status, logs it; a failed read stops the robot (a lost connection).
    pub fn poll(&mut self) -> Result<RobotStatus> {
        match self.device.status() {
            Ok(s) => {
                self.log.push(LogEntry::Reading {
                    rod_steps: s.rod_steps,
                    stage_steps: s.stage_steps,
                    encoder_counts: s.encoder_counts,
                    slide_um: s.slide_um,
                    moving: s.moving,
                });
                Ok(s)
            }
            Err(e) => Err(self.halt(format!("connection to the robot lost: {e}"))),
        }
    }

    /// The joints the status stands for (stage from its counters, crank and roll from the
    /// encoders).
    pub fn joints(&self, s: &RobotStatus) -> Joints {
        self.robot.joints_at(s.stage_steps, s.encoder_counts)
    }

    /// The model's crank and roll at rod counters `steps`.
    fn model_angles(&self, steps: [i64; 2]) -> Result<[f64; 2]> {
        self.robot
            .drive
            .angles_at(steps)
            .map(|(c, r)| [c, r])
            .map_err(|_| Error::Internal(format!("rod counters {steps:?} beyond the rods")))
    }

    /// Sends `target` and polls until the move ends, watching the encoders against the steps.
    fn execute(&mut self, target: RobotTarget, start: &RobotStatus) -> Result<RobotStatus> {
        self.log.push(LogEntry::Command {
            rod_steps: target.rod_steps,
            stage_steps: target.stage_steps,
        });
        if let Err(e) = self.device.start_move(target) {
            return Err(self.halt(format!("move not accepted: {e}")));
        }
        let start_model = self.model_angles(start.rod_steps)?;
        let start_encoder = self.robot.drive.encoder_angles(start.encoder_counts);
        let backlash = self.options.max_backlash_steps as f64 * self.robot.drive.mm_per_step;
        // The rods' dead band seen at the joints: the crank through the lever, the roll
        // through the spacing (both rods' share).
        let slack = [
            backlash / self.robot.drive.lever_mm,
            2.0 * backlash / self.robot.drive.spacing_mm,
        ];
        for _ in 0..self.options.max_polls {
            let s = self.poll()?;
            let model = self.model_angles(s.rod_steps)?;
            let encoder = self.robot.drive.encoder_angles(s.encoder_counts);
            for (k, name) in [(0, "crank"), (1, "roll")] {
                let expected = start_encoder[k] + model[k] - start_model[k];
                let moved = (model[k] - start_model[k]).abs();
                let limit = self.options.following_error_rad
                    + slack[k]
                    + self.options.following_error_share * moved;
                if s.encoder_counts[k] == start.encoder_counts[k] && moved > limit {
                    return Err(self.halt(format!(
                        "the {name} encoder stopped counting: the steps sent turn it {:.3}° and it reads no change",
                        moved.to_degrees()
                    )));
                }
                if (encoder[k] - expected).abs() > limit {
                    return Err(self.halt(format!(
                        "following error on the {name}: the encoder reads {:.3}° from where the steps sent should have put it (limit {:.3}°)",
                        (encoder[k] - expected).to_degrees(),
                        limit.to_degrees()
                    )));
                }
            }
            if !s.moving {
                return Ok(s);
            }
        }
        Err(self.halt(format!(
            "the move did not finish in {} polls",
            self.options.max_polls
        )))
    }

    /// After a move from `before` to `after`, the dead band of each `reversed` rod as the
    /// encoders saw it (steps sent beyond the rod travel the encoders' angles imply),
    /// averaged into the estimate and held under the tolerated most.
    fn learn_backlash(&mut self, before: &RobotStatus, after: &RobotStatus, reversed: [bool; 2]) {
        let drive = self.robot.drive;
        let travel = |s: &RobotStatus| {
            let [c, r] = drive.encoder_angles(s.encoder_counts);
            drive.rod_travel(c, r)
        };
        let (t0, t1) = (travel(before), travel(after));
        for k in (0..2).filter(|&k| reversed[k]) {
            let sent = (after.rod_steps[k] - before.rod_steps[k]) as f64;
            let moved = (t1[k] - t0[k]) / drive.mm_per_step;
            let lost = (sent - moved) * sent.signum();
            let estimate = 0.5 * (self.backlash_steps[k] + lost);
            self.backlash_steps[k] = estimate.clamp(0.0, self.options.max_backlash_steps as f64);
        }
    }

    /// Whether rod counters `rods` and stage counters `stage`, sent from status `s` with the
    /// joints `at`, keep the joints in range as the model predicts them from where the
    /// encoders are (backlash apart), give or take two counts of the encoders' rounding.
    fn predicted_in_range(
        &self,
        s: &RobotStatus,
        at: &Joints,
        rods: [i64; 2],
        stage: [i64; 2],
    ) -> Result<()> {
        let (now, next) = (self.model_angles(s.rod_steps)?, self.model_angles(rods)?);
        let drive = &self.robot.drive;
        let predicted = Joints {
            stage_mm: drive.stage_mm(stage),
            crank_rad: at.crank_rad + next[0] - now[0],
            roll_rad: at.roll_rad + next[1] - now[1],
        };
        let margin = 2.0 * drive.encoder_rad_per_count();
        let mut widened = self.robot;
        for range in [&mut widened.limits.crank_rad, &mut widened.limits.roll_rad] {
            *range = [range[0] - margin, range[1] + margin];
        }
        widened
            .check_limits(&predicted)
            .map_err(|e| Error::Usage(e.to_string()))
    }

    /// Moves to `target` (crank and roll closed on the encoders, the stage approached from
    /// below) and returns the joints the encoders and counters read at the end. Refuses,
    /// without sending anything, a target outside the ranges or where the linkage is near a
    /// dead centre; stops the robot on any fault.
    pub fn move_to(&mut self, target: &Joints) -> Result<Joints> {
        self.robot
            .check_limits(target)
            .and_then(|()| self.robot.forward(target).map(|_| ()))
            .map_err(|e| Error::Usage(format!("move refused: {e}")))?;
        let drive = self.robot.drive;
        let goal_counts = drive.encoder_counts(target.crank_rad, target.roll_rad);
        let goal_angles = drive.encoder_angles(goal_counts);
        let goal_stage = drive.stage_steps(target.stage_mm);
        let mut s = self.poll()?;
        // From below, but never from below the stage's travel (a goal near its lower end is
        // approached from the end).
        let approach = [0, 1].map(|k| {
            let lowest =
                (self.robot.limits.stage_mm[k][0] / drive.stage_mm_per_step[k]).ceil() as i64;
            if goal_stage[k] < s.stage_steps[k] + self.options.stage_approach_steps {
                (goal_stage[k] - self.options.stage_approach_steps).max(lowest)
            } else {
                goal_stage[k]
            }
        });
        let mut stage = approach;
        // Per joint, the share of the remaining error a correction asks for, halved at each
        // overshoot: whole-count moves from near a count's edge can hop across the goal's
        // count for ever; halving the step brackets it.
        let mut gain = [1.0f64; 2];
        let mut last_error = [0i64; 2];

        for _ in 0..=self.options.max_corrections {
            let at = self.joints(&s);
            if s.encoder_counts == goal_counts && s.stage_steps == goal_stage {
                return Ok(at);
            }
            let from = drive.rod_travel(at.crank_rad, at.roll_rad);
            let now = [at.crank_rad, at.roll_rad];
            let mut aim = [0.0; 2];
            for k in 0..2 {
                let error = goal_counts[k] - s.encoder_counts[k];
                if error * last_error[k] < 0 {
                    gain[k] = (gain[k] * 0.5).max(1.0 / 16.0);
                }
                if error != 0 {
                    last_error[k] = error;
                }
                // From the centre of the count read towards the centre of the goal's.
                aim[k] = now[k] + gain[k] * (goal_angles[k] - now[k]);
            }
            let to = drive.rod_travel(aim[0], aim[1]);
            let delta = [0, 1].map(|k| ((to[k] - from[k]) / drive.mm_per_step).round() as i64);
            // A rod that turns back first takes up its dead band.
            let reversed = [0, 1].map(|k| {
                delta[k] != 0
                    && self.rod_direction[k] != 0
                    && delta[k].signum() != self.rod_direction[k]
            });
            let rods = [0, 1].map(|k| {
                let takeup = if reversed[k] {
                    delta[k].signum() * self.backlash_steps[k].round() as i64
                } else {
                    0
                };
                s.rod_steps[k] + delta[k] + takeup
            });
            if let Err(e) = self.predicted_in_range(&s, &at, rods, stage) {
                return Err(self.halt(format!("a correction would leave the ranges: {e}")));
            }
            let before = s;
            s = self.execute(
                RobotTarget {
                    rod_steps: rods,
                    stage_steps: stage,
                },
                &s,
            )?;
            self.learn_backlash(&before, &s, reversed);
            for (direction, d) in self.rod_direction.iter_mut().zip(delta) {
                if d != 0 {
                    *direction = d.signum();
                }
            }
            stage = goal_stage;
        }
        Err(self.halt(format!(
            "the joints did not settle in {} corrections: encoders at {:?}, goal {:?}",
            self.options.max_corrections, s.encoder_counts, goal_counts
        )))
    }

    /// Guides the dentist's slide to `depth_mm` (the slide's reading at the planned apex):
    /// polls the slide, shows Advance, Near and Stop, and holds the pose `hold` (encoder
    /// counts) while the drill goes in — a robot pushed off it is stopped and the cue set to
    /// Stop. Returns the slide's reading when it has come to rest after Stop (mm).
    pub fn guide_depth(
        &mut self,
        depth_mm: f64,
        hold: [i64; 2],
        progress: &mut dyn FnMut(DepthProgress),
    ) -> Result<f64> {
        let mut shown = DepthCue::Off;
        let mut still = 0;
        let mut last_um = None;
        for _ in 0..self.options.max_polls {
            let s = self.poll()?;
            if let Some(k) = (0..2)
                .find(|&k| (s.encoder_counts[k] - hold[k]).abs() > self.options.pose_hold_counts)
            {
                let _ = self.device.set_depth_cue(DepthCue::Stop);
                return Err(self.halt(format!(
                    "the robot was pushed off its pose while drilling: {} encoder {} counts from {}",
                    ["crank", "roll"][k],
                    s.encoder_counts[k] - hold[k],
                    hold[k]
                )));
            }
            let slide_mm = s.slide_um as f64 / 1000.0;
            let to_go_mm = depth_mm - slide_mm;
            let cue = if to_go_mm <= 0.0 {
                DepthCue::Stop
            } else if to_go_mm <= self.options.near_depth_mm {
                DepthCue::Near
            } else {
                DepthCue::Advance
            };
            if cue != shown {
                if let Err(e) = self.device.set_depth_cue(cue) {
                    return Err(self.halt(format!("depth cue not accepted: {e}")));
                }
                self.log.push(LogEntry::Cue { cue, to_go_mm });
                shown = cue;
            }
            progress(DepthProgress {
                slide_mm,
                to_go_mm,
                cue,
            });
            still = if last_um == Some(s.slide_um) {
                still + 1
            } else {
                0
            };
            last_um = Some(s.slide_um);
            if shown == DepthCue::Stop && still >= self.options.settle_polls {
                return Ok(slide_mm);
            }
        }
        Err(self.halt(format!(
            "the slide did not come to rest at the planned depth in {} polls",
            self.options.max_polls
        )))
    }
}
