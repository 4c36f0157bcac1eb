//! JSON-RPC 2.0 framed as the Language Server Protocol frames it (`Content-Length: N`, a blank
//! line, N bytes of UTF-8 JSON). Both sides of the engine's process boundaries speak it: the
//! server that CAD hosts start (`arch3d serve --stdio`, the engine answers) and the external
//! device drivers (`arch3d scan --plugin exec:PROGRAM`, the engine asks). `docs/protocol.md`
//! describes both; `docs/protocol.schema.json` is every message's JSON Schema.

mod client;
mod framing;
mod message;

pub use client::{Client, ClientError};
pub use framing::{read_frame, write_frame, Frame, FrameError, MAX_FRAME_BYTES, MAX_HEADER_BYTES};
pub use message::{
    codes, engine_error, error_message, request_message, result_message, Incoming, RpcError,
};
