//! The robot's serial driver: [`ImplantRobot`] over the line protocol. Every call sends one
//! command and waits for the reply with its sequence number; a reply that does not come within
//! the timeout, or comes garbled, is asked for once more (every command is idempotent: moves go
//! to absolute counters), and then the call fails — which the controller takes as a lost
//! connection and stops on.

use std::path::Path;
use std::time::Duration;

use arch3d_engine::device::{DepthCue, ImplantRobot, RobotStatus, RobotTarget};
use arch3d_engine::{Error, Result};

use super::port::Port;
use super::protocol::{unframe, Command, Reply, VERSION};

/// How long a reply may take: the controller answers within a millisecond; a USB adapter's
/// latency timer adds up to 16 ms.
pub const REPLY_TIMEOUT: Duration = Duration::from_millis(200);
/// Tries per command (the first and one retry).
pub const TRIES: usize = 2;

/// A robot controller on a serial line.
pub struct SerialRobot {
    port: Port,
    seq: u16,
    timeout: Duration,
}

impl SerialRobot {
    /// Opens the line at `path` and checks the controller speaks this protocol.
    pub fn connect(path: &Path) -> Result<Self> {
        Self::on(Port::open(path)?, REPLY_TIMEOUT)
    }

    /// The robot on an open `port`, replies awaited for `timeout`.
    pub fn on(port: Port, timeout: Duration) -> Result<Self> {
        let mut robot = Self {
            port,
            seq: 0,
            timeout,
        };
        match robot.call(Command::Hello)? {
            Reply::Ok(Some(v)) if v == VERSION => Ok(robot),
            other => Err(Error::Device(format!(
                "{}: the controller answered HELLO with {other:?}, not {VERSION}",
                robot.port.name()
            ))),
        }
    }

    /// Sends `command` and returns its reply; an ERR reply is an error naming it.
    fn call(&mut self, command: Command) -> Result<Reply> {
        let mut why = String::new();
        for _ in 0..TRIES {
            self.seq = (self.seq + 1) % 1000;
            let seq = self.seq;
            self.port.discard_input();
            self.port.write_line(&command.line(seq))?;
            match self.await_reply(seq)? {
                Ok(Reply::Err(code, text)) => {
                    return Err(Error::Device(format!(
                        "{}: the controller refused {command:?}: {code} {text}",
                        self.port.name()
                    )))
                }
                Ok(reply) => return Ok(reply),
                Err(reason) => why = reason,
            }
        }
        Err(Error::Device(format!(
            "{}: {why} ({TRIES} tries of {command:?})",
            self.port.name()
        )))
    }

    /// The reply numbered `seq`; Err(reason) on a timeout or a garbled line (to retry).
    fn await_reply(&mut self, seq: u16) -> Result<std::result::Result<Reply, String>> {
        let deadline = std::time::Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let Some(line) = self.port.read_line(left)? else {
                return Ok(Err(format!(
                    "no reply within {} ms",
                    self.timeout.as_millis()
                )));
            };
            let parsed = unframe(&line).and_then(Reply::parse);
            match parsed {
                Ok((s, reply)) if s == seq => return Ok(Ok(reply)),
                // A late reply to an earlier try: skip it.
                Ok(_) => continue,
                Err(e) => return Ok(Err(e)),
            }
        }
    }

    fn expect_ok(&mut self, command: Command) -> Result<()> {
        match self.call(command)? {
            Reply::Ok(_) => Ok(()),
            other => Err(Error::Device(format!(
                "{}: {command:?} answered with {other:?}",
                self.port.name()
            ))),
        }
    }
}

impl ImplantRobot for SerialRobot {
    fn start_move(&mut self, target: RobotTarget) -> Result<()> {
        self.expect_ok(Command::Move(target))
    }

    fn status(&mut self) -> Result<RobotStatus> {
        match self.call(Command::Status)? {
            Reply::Status(s) => Ok(s),
            other => Err(Error::Device(format!(
                "{}: STATUS answered with {other:?}",
                self.port.name()
            ))),
        }
    }

    fn stop(&mut self) -> Result<()> {
        self.expect_ok(Command::Stop)
    }

    fn set_depth_cue(&mut self, cue: DepthCue) -> Result<()> {
        self.expect_ok(Command::Cue(cue))
    }
}
