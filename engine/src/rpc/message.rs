//! JSON-RPC 2.0 messages: what a frame's body is (request, notification, response, or not a
//! message at all) and the errors either side answers with.

use serde_json::{json, Map, Value};

use crate::Error;

/// The error codes: JSON-RPC 2.0's, the Language Server Protocol's, and the engine's own.
pub mod codes {
    /// The body is not JSON.
    pub const PARSE_ERROR: i64 = -32700;
    /// The JSON is not a request (or the request came after `shutdown`).
    pub const INVALID_REQUEST: i64 = -32600;
    /// No such method.
    pub const METHOD_NOT_FOUND: i64 = -32601;
    /// A parameter is missing, of the wrong type, or out of range; `data.field` names it.
    pub const INVALID_PARAMS: i64 = -32602;
    /// A bug in the engine.
    pub const INTERNAL_ERROR: i64 = -32603;
    /// A request other than `initialize` before `initialize` (the LSP's code).
    pub const SERVER_NOT_INITIALIZED: i64 = -32002;
    /// The request was cancelled (the LSP's code).
    pub const REQUEST_CANCELLED: i64 = -32800;
    /// A file the request names was refused: `data.path` and `data.field` say where.
    pub const BAD_DATA: i64 = -32001;
    /// A file could not be read or written: `data.path` names it.
    pub const FILE_ERROR: i64 = -32003;
    /// A solver did not converge, or the data do not determine the answer.
    pub const SOLVE_FAILED: i64 = -32004;
    /// A device (a driver, a robot) failed.
    pub const DEVICE_ERROR: i64 = -32005;
    /// The compute device failed.
    pub const COMPUTE_ERROR: i64 = -32006;
}

/// An error answer: its code, a message for people, and data for programs.
#[derive(Debug, Clone, PartialEq)]
pub struct RpcError {
    /// One of [`codes`].
    pub code: i64,
    /// What went wrong.
    pub message: String,
    /// `path`, `field` and the like, when known.
    pub data: Option<Value>,
}

impl RpcError {
    /// An error of `code` saying `message`.
    pub fn new(code: i64, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
            data: None,
        }
    }

    /// An [`codes::INVALID_PARAMS`] error naming `field`.
    pub fn invalid_params(field: &str, message: impl std::fmt::Display) -> Self {
        Self {
            code: codes::INVALID_PARAMS,
            message: format!("params.{field}: {message}"),
            data: Some(json!({ "field": field })),
        }
    }

    /// The `error` member of a response.
    pub fn to_value(&self) -> Value {
        let mut e = json!({ "code": self.code, "message": self.message });
        if let Some(d) = &self.data {
            e["data"] = d.clone();
        }
        e
    }
}

/// The answer to an engine error: the file and field it names go into `data`.
pub fn engine_error(e: &Error) -> RpcError {
    let (code, data) = match e {
        Error::Invalid { path, field, .. } => (
            codes::BAD_DATA,
            Some(json!({ "path": path.display().to_string(), "field": field })),
        ),
        Error::Io { path, .. } => (
            codes::FILE_ERROR,
            Some(json!({ "path": path.display().to_string() })),
        ),
        Error::Usage(_) => (codes::INVALID_PARAMS, None),
        Error::Solve { .. } => (codes::SOLVE_FAILED, None),
        Error::Device(_) => (codes::DEVICE_ERROR, None),
        Error::Cancelled => (codes::REQUEST_CANCELLED, None),
        Error::Internal(_) => (codes::INTERNAL_ERROR, None),
        Error::Kernel(arch3d_kernels::Error::Input(_)) => (codes::BAD_DATA, None),
        Error::Kernel(_) => (codes::COMPUTE_ERROR, None),
    };
    RpcError {
        code,
        message: e.to_string(),
        data,
    }
}

/// What a frame's body is.
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    /// A request: answer it with its `id`.
    Request {
        /// Its id (a number or a string).
        id: Value,
        /// The method.
        method: String,
        /// The params (an object or an array; `null` when absent).
        params: Value,
    },
    /// A notification: no answer.
    Notification {
        /// The method.
        method: String,
        /// The params.
        params: Value,
    },
    /// A response to a request this side sent.
    Response {
        /// The id it answers.
        id: Value,
        /// The result, or the error.
        outcome: Result<Value, RpcError>,
    },
    /// Not a JSON-RPC 2.0 message: answer with this error (to `id`, `null` when unknown).
    Invalid {
        /// The id, when the message had a usable one.
        id: Value,
        /// Why.
        error: RpcError,
    },
}

impl Incoming {
    /// Reads a frame's body.
    pub fn parse(body: &[u8]) -> Self {
        let value: Value = match serde_json::from_slice(body) {
            Ok(v) => v,
            Err(e) => {
                return Self::Invalid {
                    id: Value::Null,
                    error: RpcError::new(codes::PARSE_ERROR, format!("not JSON: {e}")),
                }
            }
        };
        let Value::Object(m) = value else {
            let what = if value.is_array() {
                "a batch (an array): send one message per frame"
            } else {
                "not an object"
            };
            return invalid(Value::Null, what);
        };
        Self::of_object(m)
    }

    fn of_object(mut m: Map<String, Value>) -> Self {
        let id = m.remove("id");
        let usable_id = match &id {
            Some(v @ (Value::Number(_) | Value::String(_))) => Some(v.clone()),
            _ => None,
        };
        let answer_to = usable_id.clone().unwrap_or(Value::Null);
        if m.get("jsonrpc") != Some(&Value::String("2.0".into())) {
            return invalid(answer_to, "\"jsonrpc\" must be \"2.0\"");
        }
        if id.is_some() && usable_id.is_none() {
            return invalid(Value::Null, "\"id\" must be a number or a string");
        }
        if let Some(method) = m.remove("method") {
            let Value::String(method) = method else {
                return invalid(answer_to, "\"method\" must be a string");
            };
            let params = m.remove("params").unwrap_or(Value::Null);
            if !matches!(params, Value::Object(_) | Value::Array(_) | Value::Null) {
                return invalid(answer_to, "\"params\" must be an object or an array");
            }
            return match usable_id {
                Some(id) => Self::Request { id, method, params },
                None => Self::Notification { method, params },
            };
        }
        let Some(id) = usable_id else {
            return invalid(
                Value::Null,
                "neither a request (no \"method\") nor a response (no \"id\")",
            );
        };
        match (m.remove("result"), m.remove("error")) {
            (Some(result), None) => Self::Response {
                id,
                outcome: Ok(result),
            },
            (None, Some(error)) => {
                let code = error.get("code").and_then(Value::as_i64);
                let message = error.get("message").and_then(Value::as_str);
                match (code, message) {
                    (Some(code), Some(message)) => Self::Response {
                        id,
                        outcome: Err(RpcError {
                            code,
                            message: message.into(),
                            data: error.get("data").cloned(),
                        }),
                    },
                    _ => invalid(id, "\"error\" needs a numeric \"code\" and a \"message\""),
                }
            }
            _ => invalid(id, "a response has exactly one of \"result\" and \"error\""),
        }
    }
}

fn invalid(id: Value, why: &str) -> Incoming {
    Incoming::Invalid {
        id,
        error: RpcError::new(codes::INVALID_REQUEST, format!("invalid request: {why}")),
    }
}

/// A response with `result`.
pub fn result_message(id: &Value, result: Value) -> Value {
    json!({ "jsonrpc": "2.0", "id": id, "result": result })
}

/// A response with `error`.
pub fn error_message(id: &Value, error: &RpcError) -> Value {
    json!({ "jsonrpc": "2.0", "id": id, "error": error.to_value() })
}

/// A request or (without `id`) a notification.
pub fn request_message(id: Option<&Value>, method: &str, params: Value) -> Value {
    let mut m = json!({ "jsonrpc": "2.0", "method": method, "params": params });
    if let Some(id) = id {
        m["id"] = id.clone();
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_told_apart() {
        let p = |s: &str| Incoming::parse(s.as_bytes());
        assert!(matches!(
            p(r#"{"jsonrpc":"2.0","id":1,"method":"initialize"}"#),
            Incoming::Request {
                params: Value::Null,
                ..
            }
        ));
        assert!(matches!(
            p(r#"{"jsonrpc":"2.0","method":"exit"}"#),
            Incoming::Notification { .. }
        ));
        assert!(matches!(
            p(r#"{"jsonrpc":"2.0","id":"a","result":null}"#),
            Incoming::Response {
                outcome: Ok(Value::Null),
                ..
            }
        ));
        let code = |s: &str| match p(s) {
            Incoming::Invalid { error, .. } => error.code,
            other => panic!("{other:?}"),
        };
        assert_eq!(code("{"), codes::PARSE_ERROR);
        assert_eq!(code("[]"), codes::INVALID_REQUEST);
        assert_eq!(code(r#"{"id":1,"method":"x"}"#), codes::INVALID_REQUEST);
        assert_eq!(
            code(r#"{"jsonrpc":"2.0","id":[1],"method":"x"}"#),
            codes::INVALID_REQUEST
        );
        assert_eq!(
            code(r#"{"jsonrpc":"2.0","id":1,"method":7}"#),
            codes::INVALID_REQUEST
        );
        assert_eq!(
            code(r#"{"jsonrpc":"2.0","id":1,"method":"x","params":3}"#),
            codes::INVALID_REQUEST
        );
        assert_eq!(code(r#"{"jsonrpc":"2.0","id":1}"#), codes::INVALID_REQUEST);
    }
}
