//! The guidance loop (Arch3D §5): a planned implant carried from the CT into the scanner's
//! frame through the CT-to-scan registration, the pose that puts the drill on its axis
//! (Clarabel QPs), the move there closed on the encoders, and the dentist's slide guided to the
//! planned depth — with every command and reading logged. The CLI and the simulator's trials
//! only call [`guide`].

mod report;

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use serde::{Deserialize, Serialize};

pub use report::{GuideReport, GuidedImplant, SourceRow, Stat, Summary, TrialRecord};

use crate::device::ImplantRobot;
use crate::plan::{self, Implant, PlanFile};
use crate::robot::{
    optimise_pose, ControlOptions, Controller, Joints, LogEntry, PoseSolution, Robot,
};
use crate::{Error, Result};

/// The largest deviation the pose optimiser may leave at the entry or apex before a plan is
/// refused as unreachable (mm): a tenth of the accuracy the guidance is held to.
pub const REACH_TOLERANCE_MM: f64 = 0.03;

/// Where the guidance stands, for a display.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GuideProgress {
    /// The pose is found; the robot moves.
    Moving {
        /// The target joints.
        joints: Joints,
    },
    /// The robot reached the pose (as its encoders read it): where the drill axis is, and the
    /// deviations the implant would have, drilled along it to the planned depth.
    Holding {
        /// Planned entry, arch frame (mm).
        entry_arch_mm: [f64; 3],
        /// Planned apex, arch frame (mm).
        apex_arch_mm: [f64; 3],
        /// The drill axis as the encoders read it: a point on it (arch frame, mm) …
        axis_point_arch_mm: [f64; 3],
        /// … and its direction, towards the apex (unit, arch frame).
        axis_direction_arch: [f64; 3],
        /// The implant along this axis at the planned slide against the plan.
        deviations: Deviations,
    },
    /// The robot holds the pose; the dentist advances the slide.
    Drilling {
        /// Distance to the planned depth (mm; negative past it).
        to_go_mm: f64,
        /// The slide's reading (mm).
        slide_mm: f64,
        /// The cue the dentist sees.
        cue: crate::device::DepthCue,
        /// The drill's tip, arch frame (mm).
        tip_arch_mm: [f64; 3],
    },
}

/// A placed implant's deviations from its plan, as the literature on guided surgery measures
/// them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Deviations {
    /// Distance between planned and placed entry points (mm).
    pub entry_mm: f64,
    /// Distance between planned and placed apices (mm).
    pub apex_mm: f64,
    /// Angle between the planned and placed axes (degrees).
    pub angle_deg: f64,
    /// Placed depth minus planned, along the planned axis at the apex (mm; positive: deeper).
    pub depth_mm: f64,
}

impl Deviations {
    /// The deviations of the implant placed from `placed_entry` to `placed_apex` from the one
    /// planned from `entry` to `apex` (one frame, mm).
    pub fn between(
        (entry, apex): (&Point3<f64>, &Point3<f64>),
        (placed_entry, placed_apex): (&Point3<f64>, &Point3<f64>),
    ) -> Self {
        let planned = (apex - entry).normalize();
        let placed = (placed_apex - placed_entry).normalize();
        Self {
            entry_mm: (placed_entry - entry).norm(),
            apex_mm: (placed_apex - apex).norm(),
            angle_deg: planned.dot(&placed).clamp(-1.0, 1.0).acos().to_degrees(),
            depth_mm: (placed_apex - apex).dot(&planned),
        }
    }
}

/// What one guided implant needs.
#[derive(Debug, Clone, Copy)]
pub struct GuideRequest<'a> {
    /// The plan (CT frame); checked against its margins before anything moves.
    pub plan: &'a PlanFile,
    /// Which of its implants.
    pub implant: usize,
    /// `T_arch_ct` from the CT-to-scan registration.
    pub t_arch_ct: Isometry3<f64>,
    /// The robot's model (calibrated).
    pub robot: Robot,
    /// How the control loop runs.
    pub control: ControlOptions,
}

/// What the guidance did.
#[derive(Debug, Clone, PartialEq)]
pub struct GuideOutcome {
    /// The planned entry in the arch frame (mm).
    pub entry_arch: Point3<f64>,
    /// The planned apex in the arch frame (mm).
    pub apex_arch: Point3<f64>,
    /// The pose found.
    pub pose: PoseSolution,
    /// The joints the encoders and the stage's counters read after the move.
    pub joints: Joints,
    /// The slide's reading where the dentist stopped (mm).
    pub slide_mm: f64,
    /// The placed implant's deviations as the robot's model sees them (from its encoders and
    /// slide): what the clinic sees on the screen.
    pub model_deviations: Deviations,
    /// Every command and reading.
    pub log: Vec<LogEntry>,
}

/// Where the implant goes when the drill runs along `axis` to slide reading `slide_mm`: the
/// apex at the tip, the entry `length` back along the axis.
pub fn placed(
    point: &Point3<f64>,
    direction: &Unit<Vector3<f64>>,
    slide_mm: f64,
    length_mm: f64,
) -> (Point3<f64>, Point3<f64>) {
    let apex = point + direction.into_inner() * slide_mm;
    (apex - direction.into_inner() * length_mm, apex)
}

/// Guides `request`'s implant on `device`: refuses a plan that breaks a safety margin or that
/// the robot cannot reach (naming why), else moves, holds the pose, guides the slide to the
/// planned depth and returns what happened. The robot is stopped on any fault.
pub fn guide(
    device: &mut dyn ImplantRobot,
    request: &GuideRequest<'_>,
    progress: &mut dyn FnMut(GuideProgress),
) -> Result<GuideOutcome> {
    let implant: &Implant = request
        .plan
        .implants
        .get(request.implant)
        .ok_or_else(|| Error::Usage(format!("the plan has no implant {}", request.implant)))?;
    let (_, violations) = plan::check(request.plan);
    if let Some(v) = violations.iter().find(|v| v.implant == request.implant) {
        return Err(Error::Usage(format!(
            "plan refused: implant {} (site {}) is {:.2} mm from the {}, within its {:.2} mm margin",
            request.implant, implant.fdi, v.clearance_mm, v.structure, v.margin_mm
        )));
    }
    let entry_arch = request.t_arch_ct * implant.entry();
    let apex_arch = request.t_arch_ct * implant.apex();
    let robot = &request.robot;
    let pose = optimise_pose(robot, &entry_arch, &apex_arch)?;
    if pose.entry_deviation_mm.max(pose.apex_deviation_mm) > REACH_TOLERANCE_MM {
        return Err(Error::Usage(format!(
            "plan refused: implant {} (site {}) is out of the robot's reach; the nearest axis it can take misses the entry by {:.2} mm, the apex by {:.2} mm and the angle by {:.2}° (joints at {:.1} mm, {:.1} mm, crank {:.1}°, roll {:.1}°)",
            request.implant,
            implant.fdi,
            pose.entry_deviation_mm,
            pose.apex_deviation_mm,
            pose.angle_deviation_rad.to_degrees(),
            pose.joints.stage_mm[0],
            pose.joints.stage_mm[1],
            pose.joints.crank_rad.to_degrees(),
            pose.joints.roll_rad.to_degrees()
        )));
    }
    let [lo, hi] = robot.limits.slide_mm;
    if pose.slide_apex_mm > hi || pose.slide_entry_mm < lo {
        return Err(Error::Usage(format!(
            "plan refused: implant {} needs the slide from {:.1} to {:.1} mm, beyond its travel [{lo}, {hi}] mm",
            request.implant, pose.slide_entry_mm, pose.slide_apex_mm
        )));
    }
    let mut control = Controller::new(device, *robot, request.control);
    progress(GuideProgress::Moving {
        joints: pose.joints,
    });
    let outcome = (|| {
        let joints = control.move_to(&pose.joints)?;
        let reached = robot
            .forward(&joints)
            .map_err(|e| Error::Device(format!("the encoders read a pose where {e}")))?;
        let (entry_then, apex_then) = placed(
            &reached.point,
            &reached.direction,
            pose.slide_apex_mm,
            implant.length_mm,
        );
        progress(GuideProgress::Holding {
            entry_arch_mm: entry_arch.coords.into(),
            apex_arch_mm: apex_arch.coords.into(),
            axis_point_arch_mm: reached.point.coords.into(),
            axis_direction_arch: reached.direction.into_inner().into(),
            deviations: Deviations::between((&entry_arch, &apex_arch), (&entry_then, &apex_then)),
        });
        let status = control.poll()?;
        let hold = status.encoder_counts;
        let slide_mm = control.guide_depth(pose.slide_apex_mm, hold, &mut |p| {
            let tip = reached.point + reached.direction.into_inner() * p.slide_mm;
            progress(GuideProgress::Drilling {
                to_go_mm: p.to_go_mm,
                slide_mm: p.slide_mm,
                cue: p.cue,
                tip_arch_mm: tip.coords.into(),
            })
        })?;
        Ok::<_, Error>((joints, reached, slide_mm))
    })();
    let log = std::mem::take(&mut control.log);
    let (joints, axis, slide_mm) = outcome.map_err(|e| match e {
        Error::Device(m) => {
            Error::Device(format!("guidance stopped: {m} ({} log lines)", log.len()))
        }
        other => other,
    })?;
    let (placed_entry, placed_apex) =
        placed(&axis.point, &axis.direction, slide_mm, implant.length_mm);
    Ok(GuideOutcome {
        entry_arch,
        apex_arch,
        pose,
        joints,
        slide_mm,
        model_deviations: Deviations::between(
            (&entry_arch, &apex_arch),
            (&placed_entry, &placed_apex),
        ),
        log,
    })
}
