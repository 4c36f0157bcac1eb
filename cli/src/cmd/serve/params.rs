//! A request's `params` read field by field: each error names the field (`params.views:
//! expected a whole number from 2 to 16, found "ten"`), and a field the method does not know is
//! refused rather than ignored (a typing error in a host would otherwise go unnoticed).

use std::collections::BTreeSet;
use std::path::PathBuf;

use arch3d_engine::rpc::RpcError;
use serde_json::{Map, Value};

/// The params of one request.
pub(crate) struct Params {
    map: Map<String, Value>,
    read: BTreeSet<String>,
}

type Got<T> = Result<T, RpcError>;

fn found(v: &Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 40 {
        format!("{}…", s.chars().take(40).collect::<String>())
    } else {
        s
    }
}

impl Params {
    /// `params` of a request: an object, or absent (`null`: no params).
    pub(crate) fn of(params: Value) -> Got<Self> {
        match params {
            Value::Object(map) => Ok(Self {
                map,
                read: BTreeSet::new(),
            }),
            Value::Null => Ok(Self {
                map: Map::new(),
                read: BTreeSet::new(),
            }),
            _ => Err(RpcError::new(
                arch3d_engine::rpc::codes::INVALID_PARAMS,
                "params: the methods take named params (an object)",
            )),
        }
    }

    fn take(&mut self, key: &str) -> Option<&Value> {
        self.read.insert(key.to_string());
        self.map.get(key).filter(|v| !v.is_null())
    }

    /// A required field.
    fn need(&mut self, key: &str) -> Got<Value> {
        self.take(key)
            .cloned()
            .ok_or_else(|| RpcError::invalid_params(key, "missing"))
    }

    /// A required path (a non-empty string).
    pub(crate) fn path(&mut self, key: &str) -> Got<PathBuf> {
        let v = self.need(key)?;
        as_path(key, &v)
    }

    /// An optional path.
    pub(crate) fn opt_path(&mut self, key: &str) -> Got<Option<PathBuf>> {
        match self.take(key).cloned() {
            None => Ok(None),
            Some(v) => as_path(key, &v).map(Some),
        }
    }

    /// A required list of paths, at least one.
    pub(crate) fn paths(&mut self, key: &str) -> Got<Vec<PathBuf>> {
        let v = self.need(key)?;
        let Value::Array(items) = &v else {
            return Err(RpcError::invalid_params(
                key,
                format!("expected a list of paths, found {}", found(&v)),
            ));
        };
        if items.is_empty() {
            return Err(RpcError::invalid_params(key, "an empty list"));
        }
        items
            .iter()
            .enumerate()
            .map(|(i, item)| as_path(&format!("{key}[{i}]"), item))
            .collect()
    }

    /// An optional string among `allowed`.
    pub(crate) fn opt_choice(&mut self, key: &str, allowed: &[&str]) -> Got<Option<String>> {
        match self.take(key).cloned() {
            None => Ok(None),
            Some(Value::String(s)) if allowed.contains(&s.as_str()) => Ok(Some(s)),
            Some(v) => Err(RpcError::invalid_params(
                key,
                format!(
                    "expected one of {}, found {}",
                    allowed.join(", "),
                    found(&v)
                ),
            )),
        }
    }

    /// An optional whole number in `range`.
    pub(crate) fn opt_u64(
        &mut self,
        key: &str,
        range: std::ops::RangeInclusive<u64>,
    ) -> Got<Option<u64>> {
        match self.take(key).cloned() {
            None => Ok(None),
            Some(v) => match v.as_u64() {
                Some(n) if range.contains(&n) => Ok(Some(n)),
                _ => Err(RpcError::invalid_params(
                    key,
                    format!(
                        "expected a whole number from {} to {}, found {}",
                        range.start(),
                        range.end(),
                        found(&v)
                    ),
                )),
            },
        }
    }

    /// An optional finite number in `range`.
    pub(crate) fn opt_f64(
        &mut self,
        key: &str,
        range: std::ops::RangeInclusive<f64>,
    ) -> Got<Option<f64>> {
        match self.take(key).cloned() {
            None => Ok(None),
            Some(v) => match v.as_f64() {
                Some(x) if x.is_finite() && range.contains(&x) => Ok(Some(x)),
                _ => Err(RpcError::invalid_params(
                    key,
                    format!(
                        "expected a number from {} to {}, found {}",
                        range.start(),
                        range.end(),
                        found(&v)
                    ),
                )),
            },
        }
    }

    /// An optional non-empty list of positive finite numbers.
    pub(crate) fn opt_positive_list(&mut self, key: &str) -> Got<Option<Vec<f64>>> {
        let Some(v) = self.take(key).cloned() else {
            return Ok(None);
        };
        let list: Option<Vec<f64>> = v.as_array().and_then(|items| {
            items
                .iter()
                .map(|x| x.as_f64().filter(|x| x.is_finite() && *x > 0.0))
                .collect()
        });
        match list {
            Some(l) if !l.is_empty() => Ok(Some(l)),
            _ => Err(RpcError::invalid_params(
                key,
                format!("expected a list of positive numbers, found {}", found(&v)),
            )),
        }
    }

    /// An optional boolean.
    pub(crate) fn opt_bool(&mut self, key: &str) -> Got<Option<bool>> {
        match self.take(key).cloned() {
            None => Ok(None),
            Some(Value::Bool(b)) => Ok(Some(b)),
            Some(v) => Err(RpcError::invalid_params(
                key,
                format!("expected true or false, found {}", found(&v)),
            )),
        }
    }

    /// An optional value of any JSON type, for the method to read itself.
    pub(crate) fn opt_value(&mut self, key: &str) -> Option<Value> {
        self.take(key).cloned()
    }

    /// Refuses a field the method did not read.
    pub(crate) fn done(self) -> Got<()> {
        match self.map.keys().find(|k| !self.read.contains(*k)) {
            None => Ok(()),
            Some(k) => {
                let known: Vec<&str> = self.read.iter().map(String::as_str).collect();
                Err(RpcError::invalid_params(
                    k,
                    format!(
                        "not a parameter of this method (it takes: {})",
                        if known.is_empty() {
                            "none".to_string()
                        } else {
                            known.join(", ")
                        }
                    ),
                ))
            }
        }
    }
}

fn as_path(key: &str, v: &Value) -> Got<PathBuf> {
    match v {
        Value::String(s) if !s.is_empty() && !s.contains('\0') => Ok(PathBuf::from(s)),
        _ => Err(RpcError::invalid_params(
            key,
            format!("expected a path (a non-empty string), found {}", found(v)),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn errors_name_the_field() {
        let mut p = Params::of(json!({"views": "ten", "rig": 3, "extra": 1})).expect("object");
        let e = p.opt_u64("views", 2..=16).expect_err("a string");
        assert_eq!(e.data, Some(json!({"field": "views"})));
        assert!(e.message.contains("params.views") && e.message.contains("\"ten\""));
        assert!(p
            .path("rig")
            .expect_err("a number")
            .message
            .contains("params.rig"));
        assert!(p
            .path("capture")
            .expect_err("missing")
            .message
            .contains("missing"));
        let e = p.done().expect_err("extra");
        assert!(e.message.contains("params.extra") && e.message.contains("capture, rig, views"));
        assert!(Params::of(json!([1, 2])).is_err());
    }
}
