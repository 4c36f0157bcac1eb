//! The engine as a JSON-RPC client of a driver process (an external scanner or robot driver):
//! one request at a time, each answered within its timeout or the driver is stopped. A driver
//! that exits, hangs, or answers out of turn gives an error that says which, with the last
//! lines it wrote to its standard error.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;

use super::framing::{read_frame, write_frame, Frame, MAX_FRAME_BYTES};
use super::message::{request_message, Incoming, RpcError};

/// Lines of a driver's standard error kept for its error messages.
const STDERR_LINES: usize = 8;

/// What the reader says when the driver's output ends.
const CLOSED: &str = "closed its output";

/// Why a call to a driver failed.
#[derive(Debug)]
pub enum ClientError {
    /// The driver could not be started.
    Spawn(std::io::Error),
    /// It exited (or closed its output) before answering.
    Exited {
        /// How it exited, when known.
        status: Option<std::process::ExitStatus>,
    },
    /// It did not answer in time; it has been stopped.
    Timeout(Duration),
    /// It sent something other than the answer awaited.
    OutOfTurn(String),
    /// It answered with an error.
    Answered(RpcError),
    /// Writing to it failed.
    Io(std::io::Error),
}

/// A driver process spoken to over its standard input and output.
pub struct Client {
    command: String,
    child: Child,
    stdin: Option<ChildStdin>,
    incoming: Receiver<Result<Incoming, String>>,
    stderr: Arc<Mutex<VecDeque<String>>>,
    next_id: i64,
}

impl Client {
    /// Starts `command` (a shell command line) as a driver.
    pub fn spawn(command: &str) -> Result<Self, ClientError> {
        let mut child = Command::new("sh")
            .arg("-c")
            .arg(command)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(ClientError::Spawn)?;
        let (tx, incoming) = channel();
        let stdout = child.stdout.take();
        std::thread::spawn(move || {
            let Some(stdout) = stdout else { return };
            let mut reader = BufReader::new(stdout);
            loop {
                let message = match read_frame(&mut reader, MAX_FRAME_BYTES) {
                    Ok(Frame::Body(b)) => Ok(Incoming::parse(&b)),
                    Ok(Frame::Eof) => Err(CLOSED.to_string()),
                    Err(e) => Err(e.to_string()),
                };
                let last = message.is_err();
                if tx.send(message).is_err() || last {
                    return;
                }
            }
        });
        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        if let Some(err) = child.stderr.take() {
            let lines = stderr.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(err).lines().map_while(Result::ok) {
                    let mut l = lines.lock().unwrap_or_else(|p| p.into_inner());
                    if l.len() == STDERR_LINES {
                        l.pop_front();
                    }
                    l.push_back(line);
                }
            });
        }
        Ok(Self {
            command: command.to_string(),
            stdin: child.stdin.take(),
            child,
            incoming,
            stderr,
            next_id: 1,
        })
    }

    /// The command line the driver was started with.
    pub fn command(&self) -> &str {
        &self.command
    }

    /// The last lines the driver wrote to its standard error.
    pub fn stderr_tail(&self) -> Vec<String> {
        self.stderr
            .lock()
            .map(|l| l.iter().cloned().collect())
            .unwrap_or_default()
    }

    /// Calls `method` with `params` and waits up to `timeout` for the answer.
    pub fn call(
        &mut self,
        method: &str,
        params: Value,
        timeout: Duration,
    ) -> Result<Value, ClientError> {
        let id = Value::from(self.next_id);
        self.next_id += 1;
        let message = request_message(Some(&id), method, params);
        let stdin = self
            .stdin
            .as_mut()
            .ok_or(ClientError::Exited { status: None })?;
        if let Err(e) = write_frame(stdin, &message) {
            return Err(match e.kind() {
                std::io::ErrorKind::BrokenPipe => self.exited(),
                _ => ClientError::Io(e),
            });
        }
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self.incoming.recv_timeout(left) {
                Ok(Ok(Incoming::Response { id: got, outcome })) if got == id => {
                    return outcome.map_err(ClientError::Answered);
                }
                Ok(Ok(Incoming::Response { id: got, .. })) => {
                    return Err(self.out_of_turn(format!(
                        "an answer to request {got} while request {id} (`{method}`) was awaited"
                    )))
                }
                // A driver's log lines: `$/log` and other `$/` notifications are not answers.
                Ok(Ok(Incoming::Notification { method: m, .. })) if m.starts_with("$/") => {}
                Ok(Ok(Incoming::Notification { method: m, .. }))
                | Ok(Ok(Incoming::Request { method: m, .. })) => {
                    return Err(self.out_of_turn(format!(
                        "a message of its own (`{m}`) while `{method}` was awaited"
                    )))
                }
                Ok(Ok(Incoming::Invalid { error, .. })) => {
                    return Err(self.out_of_turn(format!(
                        "something that is not an answer to `{method}`: {}",
                        error.message
                    )))
                }
                Ok(Err(why)) if why != CLOSED => {
                    return Err(self.out_of_turn(format!("what is not a frame ({why})")))
                }
                Ok(Err(_)) | Err(RecvTimeoutError::Disconnected) => return Err(self.exited()),
                Err(RecvTimeoutError::Timeout) => {
                    self.stop();
                    return Err(ClientError::Timeout(timeout));
                }
            }
        }
    }

    /// Sends the notification `method` (no answer is awaited).
    pub fn notify(&mut self, method: &str, params: Value) -> Result<(), ClientError> {
        let stdin = self
            .stdin
            .as_mut()
            .ok_or(ClientError::Exited { status: None })?;
        write_frame(stdin, &request_message(None, method, params)).map_err(ClientError::Io)
    }

    /// Closes the driver's input and waits up to `grace` for it to exit, then stops it.
    pub fn close(mut self, grace: Duration) {
        self.stdin = None;
        let until = std::time::Instant::now() + grace;
        while std::time::Instant::now() < until {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.stop();
    }

    fn out_of_turn(&mut self, what: String) -> ClientError {
        self.stop();
        ClientError::OutOfTurn(what)
    }

    /// The error for a driver that has gone: its exit status, once it has one.
    fn exited(&mut self) -> ClientError {
        let until = std::time::Instant::now() + Duration::from_secs(1);
        let mut status = None;
        while std::time::Instant::now() < until {
            if let Ok(Some(s)) = self.child.try_wait() {
                status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        if status.is_none() {
            self.stop();
        }
        ClientError::Exited { status }
    }

    fn stop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.stop();
        }
    }
}

impl ClientError {
    /// The engine error for this failure of `client`'s call `method`.
    pub fn into_engine(self, client: &Client, method: &str) -> crate::Error {
        let what = match self {
            Self::Spawn(e) => format!("could not be started: {e}"),
            Self::Exited { status: Some(s) } => format!("exited ({s}) during `{method}`"),
            Self::Exited { status: None } => format!("closed its output during `{method}`"),
            Self::Timeout(t) => format!(
                "did not answer `{method}` within {:.1} s (stopped)",
                t.as_secs_f64()
            ),
            Self::OutOfTurn(what) => format!("answered out of turn: {what} (stopped)"),
            Self::Answered(e) => format!("refused `{method}`: {} (code {})", e.message, e.code),
            Self::Io(e) => format!("could not be written to during `{method}`: {e}"),
        };
        let tail = client.stderr_tail();
        let tail = if tail.is_empty() {
            String::new()
        } else {
            format!("; its last words: {}", tail.join(" | "))
        };
        crate::Error::Device(format!("driver `{}` {what}{tail}", client.command()))
    }
}
