//! A firmware simulator: the robot controller's side of the line protocol, over a serial port
//! (a pty's master in the tests and in `arch3d sim robot-firmware`), driving any
//! [`ImplantRobot`] — the simulated robot. Like the real firmware it refuses moves beyond its own
//! step limits, answers a garbled line with `ERR CHECKSUM`, and stops the motors when the host
//! falls silent during a move (its watchdog).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use arch3d_engine::device::ImplantRobot;
use arch3d_engine::Result;

use super::port::Port;
use super::protocol::{unframe, Command, Reply, VERSION};

/// How the firmware behaves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirmwareConfig {
    /// Largest |counter| of either rod motor (steps).
    pub rod_limit_steps: i64,
    /// Largest |counter| of each stage axis (steps).
    pub stage_limit_steps: [i64; 2],
    /// Motors stop when no command comes for this long during a move.
    pub watchdog: Duration,
    /// Stop answering after this many commands (a pulled cable, for the tests).
    pub silent_after: Option<usize>,
}

/// The firmware on `port`, driving `robot`.
pub struct Firmware<R: ImplantRobot> {
    port: Port,
    robot: R,
    config: FirmwareConfig,
    commands: usize,
    moving: bool,
    last_command: Instant,
}

impl<R: ImplantRobot> Firmware<R> {
    /// The firmware serving `robot` on `port`.
    pub fn new(port: Port, robot: R, config: FirmwareConfig) -> Self {
        Self {
            port,
            robot,
            config,
            commands: 0,
            moving: false,
            last_command: Instant::now(),
        }
    }

    /// The robot it drives (to read the simulator's truth after a run).
    pub fn into_robot(self) -> R {
        self.robot
    }

    fn answer(&mut self, command: Command) -> Reply {
        let result = match command {
            Command::Hello => return Reply::Ok(Some(VERSION.into())),
            Command::Move(t) => {
                let rods = t
                    .rod_steps
                    .iter()
                    .all(|s| s.abs() <= self.config.rod_limit_steps);
                let stage =
                    (0..2).all(|k| t.stage_steps[k].abs() <= self.config.stage_limit_steps[k]);
                if !(rods && stage) {
                    return Reply::Err(
                        "RANGE".into(),
                        format!(
                            "target {:?} {:?} beyond the step limits",
                            t.rod_steps, t.stage_steps
                        ),
                    );
                }
                self.moving = true;
                self.robot.start_move(t).map(|()| None)
            }
            Command::Status => self.robot.status().map(|s| {
                self.moving = s.moving;
                Some(s)
            }),
            Command::Stop => {
                self.moving = false;
                self.robot.stop().map(|()| None)
            }
            Command::Cue(c) => self.robot.set_depth_cue(c).map(|()| None),
        };
        match result {
            Ok(Some(status)) => Reply::Status(status),
            Ok(None) => Reply::Ok(None),
            Err(e) => Reply::Err("FAULT".into(), e.to_string()),
        }
    }

    /// Serves commands until `stop` is raised.
    pub fn serve(&mut self, stop: &AtomicBool) -> Result<()> {
        while !stop.load(Ordering::Relaxed) {
            if self.moving && self.last_command.elapsed() > self.config.watchdog {
                self.moving = false;
                self.robot.stop()?;
            }
            // No host on the line yet, or one that hung up: wait for the next.
            let line = match self.port.read_line(Duration::from_millis(20)) {
                Ok(Some(line)) => line,
                Ok(None) => continue,
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(10));
                    continue;
                }
            };
            self.last_command = Instant::now();
            self.commands += 1;
            if self.config.silent_after.is_some_and(|n| self.commands > n) {
                continue;
            }
            let (seq, reply) = match unframe(&line).and_then(Command::parse) {
                Ok((seq, command)) => (seq, self.answer(command)),
                Err(e) => (0, Reply::Err("CHECKSUM".into(), e)),
            };
            if self.port.write_line(&reply.line(seq)).is_err() {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        Ok(())
    }
}
