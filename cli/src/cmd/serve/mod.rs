//! `arch3d serve --stdio`: the engine as a JSON-RPC 2.0 server over standard input and output,
//! framed as the Language Server Protocol frames it, for CAD hosts (the Blender add-on) that
//! drive the pipeline across a process boundary. `docs/protocol.md` is the protocol.
//!
//! The reader (this thread) takes every frame as it comes: it answers what is wrong with a
//! message at once, handles `initialize`, `$/cancelRequest` and `exit` itself, and queues the
//! other requests for one worker thread, which answers them in order and sends `$/progress`
//! while it works. A request that fails, or panics, gets an error and the server goes on.

mod methods;
mod params;

use std::collections::HashMap;
use std::io::{BufReader, Write};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::{Arc, Mutex};

use arch3d_engine::rpc::{
    codes, error_message, read_frame, request_message, result_message, write_frame, Frame,
    FrameError, Incoming, RpcError, MAX_FRAME_BYTES,
};
use arch3d_engine::scan::Cancel;
use arch3d_engine::{Error, Result};
use clap::Args;
use serde_json::{json, Value};

/// The protocol's version, in `initialize`'s answer: a host checks it.
pub(crate) const PROTOCOL_VERSION: u32 = 1;

/// Requests queued behind the one running before the reader waits (memory stays bounded
/// whatever a host sends).
const QUEUE: usize = 64;

/// `arch3d serve`.
#[derive(Args, Debug)]
pub(crate) struct ServeArgs {
    /// Serve over standard input and output (the only transport).
    #[arg(long)]
    stdio: bool,
}

/// The frames going out, one at a time.
#[derive(Clone)]
struct Out(Arc<Mutex<Box<dyn Write + Send>>>);

impl Out {
    fn send(&self, message: &Value) {
        let mut w = self.0.lock().unwrap_or_else(|p| p.into_inner());
        // A host that has gone cannot be told; the reader sees its end of the stream.
        let _ = write_frame(&mut *w, message);
    }

    fn answer(&self, id: &Value, outcome: std::result::Result<Value, RpcError>) {
        match outcome {
            Ok(v) => self.send(&result_message(id, v)),
            Err(e) => self.send(&error_message(id, &e)),
        }
    }
}

/// Sends a request's `$/progress` notifications: `begin` when it starts, `report` whenever its
/// message or percentage changes (a repeat is not sent), `end` when it is answered.
pub(crate) struct Reporter {
    out: Out,
    token: Value,
    last: Option<Value>,
}

impl Reporter {
    fn begin(out: Out, token: Value, title: &str) -> Self {
        out.send(&request_message(
            None,
            "$/progress",
            json!({"token": token, "value": {"kind": "begin", "title": title}}),
        ));
        Self {
            out,
            token,
            last: None,
        }
    }

    /// Reports `message` and, when known, the share of the work done (0 to 1).
    pub(crate) fn report(&mut self, message: &str, share: Option<f64>) {
        let mut value = json!({"kind": "report", "message": message});
        if let Some(s) = share {
            value["percentage"] = json!((100.0 * s.clamp(0.0, 1.0)).round() as u32);
        }
        if self.last.as_ref() == Some(&value) {
            return;
        }
        self.last = Some(value.clone());
        self.out.send(&request_message(
            None,
            "$/progress",
            json!({"token": self.token, "value": value}),
        ));
    }

    fn end(self) {
        self.out.send(&request_message(
            None,
            "$/progress",
            json!({"token": self.token, "value": {"kind": "end"}}),
        ));
    }
}

/// Work for the worker.
enum Job {
    Run {
        id: Value,
        method: String,
        params: Value,
        cancel: Cancel,
    },
    Shutdown {
        id: Value,
    },
}

/// Where the conversation is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Before `initialize`.
    Waiting,
    /// Serving.
    Serving,
    /// After `shutdown`: only `exit`.
    ShutDown,
}

/// Requests queued or running, by id (their JSON text), with their cancel flags.
type Pending = Arc<Mutex<HashMap<String, Cancel>>>;

/// `arch3d serve --stdio`: serves until `exit` or the end of the input; exits 0 after a
/// `shutdown`, 1 without one (as a language server does).
pub(crate) fn serve(a: ServeArgs) -> Result<()> {
    if !a.stdio {
        return Err(Error::Usage(
            "serve: give --stdio (the only transport: JSON-RPC over standard input and output)"
                .into(),
        ));
    }
    let out = Out(Arc::new(Mutex::new(Box::new(std::io::stdout()))));
    let code = run(BufReader::new(std::io::stdin().lock()), out);
    std::process::exit(code)
}

fn run<R: std::io::BufRead>(mut input: R, out: Out) -> i32 {
    let pending: Pending = Arc::default();
    let (jobs, queue) = sync_channel::<Job>(QUEUE);
    let mut queue = Some(queue);
    let mut phase = Phase::Waiting;
    let mut worker = None;
    let code = loop {
        let body = match read_frame(&mut input, MAX_FRAME_BYTES) {
            Ok(Frame::Body(b)) => b,
            Ok(Frame::Eof) => break i32::from(phase != Phase::ShutDown),
            Err(e @ (FrameError::Header(_) | FrameError::TooLarge { .. })) => {
                out.send(&error_message(
                    &Value::Null,
                    &RpcError::new(codes::INVALID_REQUEST, e.to_string()),
                ));
                continue;
            }
            Err(e) => {
                eprintln!("arch3d serve: {e}");
                break 1;
            }
        };
        match Incoming::parse(&body) {
            Incoming::Invalid { id, error } => out.send(&error_message(&id, &error)),
            // Answers to requests this server never sends.
            Incoming::Response { .. } => {}
            Incoming::Notification { method, params } => match method.as_str() {
                "exit" => break i32::from(phase != Phase::ShutDown),
                "$/cancelRequest" => {
                    if let Some(id) = params.get("id") {
                        let flags = pending.lock().unwrap_or_else(|p| p.into_inner());
                        if let Some(c) = flags.get(&id.to_string()) {
                            c.cancel();
                        }
                    }
                }
                // Other notifications ask for nothing this server does.
                _ => {}
            },
            Incoming::Request { id, method, params } => {
                let refuse = |code, message: String| {
                    out.send(&error_message(&id, &RpcError::new(code, message)))
                };
                match (phase, method.as_str()) {
                    (Phase::ShutDown, _) => refuse(
                        codes::INVALID_REQUEST,
                        format!(
                            "`{method}` after shutdown: only the exit notification is accepted"
                        ),
                    ),
                    (Phase::Waiting, "initialize") => match methods::initialize(params) {
                        Ok((session, answer)) => {
                            if let Some(q) = queue.take() {
                                let (out, pending) = (out.clone(), pending.clone());
                                worker = Some(std::thread::spawn(move || {
                                    work(session, q, out, pending)
                                }));
                            }
                            phase = Phase::Serving;
                            out.answer(&id, Ok(answer));
                        }
                        Err(e) => out.answer(&id, Err(e)),
                    },
                    (Phase::Waiting, _) => refuse(
                        codes::SERVER_NOT_INITIALIZED,
                        format!("`{method}` before initialize"),
                    ),
                    (Phase::Serving, "initialize") => refuse(
                        codes::INVALID_REQUEST,
                        "initialize was called already".into(),
                    ),
                    (Phase::Serving, m) if !methods::METHODS.contains(&m) => {
                        refuse(codes::METHOD_NOT_FOUND, format!("no method `{method}`"))
                    }
                    (Phase::Serving, "shutdown") => {
                        phase = Phase::ShutDown;
                        let _ = jobs.send(Job::Shutdown { id });
                    }
                    (Phase::Serving, _) => {
                        let key = id.to_string();
                        let cancel = Cancel::new();
                        let taken = {
                            let mut flags = pending.lock().unwrap_or_else(|p| p.into_inner());
                            let taken = flags.contains_key(&key);
                            if !taken {
                                flags.insert(key, cancel.clone());
                            }
                            taken
                        };
                        if taken {
                            refuse(
                                codes::INVALID_REQUEST,
                                format!("id {id} is the id of a request still in progress"),
                            );
                        } else {
                            let _ = jobs.send(Job::Run {
                                id,
                                method,
                                params,
                                cancel,
                            });
                        }
                    }
                }
            }
        }
    };
    // Whatever runs stops at its next step; the worker ends when the queue is dropped.
    for c in pending.lock().unwrap_or_else(|p| p.into_inner()).values() {
        c.cancel();
    }
    drop(jobs);
    if let Some(w) = worker {
        let _ = w.join();
    }
    code
}

/// The worker: runs the queued requests in order, each with its progress and cancel flag; a
/// panic in one becomes its internal error.
fn work(session: methods::Session, queue: Receiver<Job>, out: Out, pending: Pending) {
    for job in queue {
        match job {
            Job::Shutdown { id } => out.answer(&id, Ok(Value::Null)),
            Job::Run {
                id,
                method,
                params,
                cancel,
            } => {
                let outcome = if cancel.is_cancelled() {
                    Err(arch3d_engine::rpc::engine_error(&Error::Cancelled))
                } else {
                    let mut reporter = Reporter::begin(out.clone(), id.clone(), &method);
                    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        methods::call(&session, &method, params, (&mut reporter, &cancel))
                    }))
                    .unwrap_or_else(|panic| {
                        let what = panic
                            .downcast_ref::<&str>()
                            .map(|s| s.to_string())
                            .or_else(|| panic.downcast_ref::<String>().cloned())
                            .unwrap_or_default();
                        Err(RpcError::new(
                            codes::INTERNAL_ERROR,
                            format!("internal error (a bug; please report it): `{method}` panicked: {what}"),
                        ))
                    });
                    reporter.end();
                    outcome
                };
                pending
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .remove(&id.to_string());
                out.answer(&id, outcome);
            }
        }
    }
}

/// Threads for the CPU passes.
pub(crate) fn threads() -> usize {
    super::threads()
}
