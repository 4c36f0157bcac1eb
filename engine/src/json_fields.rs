//! Path-aware reading of JSON documents, so that an error names the file and the field
//! (`cameras[1].model.fx`), and a NaN or infinity is caught by name even though JSON has no
//! literal for it.

use std::path::Path;

use serde_json::{Map, Value};

use crate::error::{Error, Result};

/// Prefix of the string a bare NaN or infinity becomes before parsing, so that [`number`] can
/// name the field that held it.
const NON_FINITE: &str = "__arch3d_non_finite__:";

/// Parses `text` as JSON. Bare `NaN`, `Infinity` and `-Infinity` tokens (which some writers
/// emit) are kept as markers so that reading the field reports them.
pub fn parse(path: &Path, text: &str) -> Result<Value> {
    let marked = mark_non_finite(text);
    serde_json::from_str(&marked).map_err(|e| {
        Error::invalid(
            path,
            format!("line {} column {}", e.line(), e.column()),
            format!("not valid JSON: {e}"),
        )
    })
}

fn mark_non_finite(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut in_string = false;
    let mut escaped = false;
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            out.push(c);
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
            rest = &rest[c.len_utf8()..];
            continue;
        }
        if c == '"' {
            in_string = true;
        }
        let token = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|t| rest.starts_with(t));
        if let Some(t) = token {
            out.push('"');
            out.push_str(NON_FINITE);
            out.push_str(t);
            out.push('"');
            rest = &rest[t.len()..];
        } else {
            out.push(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    out
}

/// A JSON object with the file and the path it was found at, for error messages.
#[derive(Clone, Copy)]
pub struct Fields<'a> {
    /// The file it came from.
    pub path: &'a Path,
    /// Where in the document (empty for the root).
    pub at: &'a str,
    /// The object.
    pub map: &'a Map<String, Value>,
}

impl<'a> Fields<'a> {
    /// The root object of a document.
    pub fn root(path: &'a Path, value: &'a Value) -> Result<Self> {
        match value {
            Value::Object(map) => Ok(Self { path, at: "", map }),
            _ => Err(Error::invalid(path, "(document)", "expected a JSON object")),
        }
    }

    /// The full name of a field of this object.
    pub fn name(&self, key: &str) -> String {
        if self.at.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.at)
        }
    }

    /// An error about `key`.
    pub fn error(&self, key: &str, message: impl Into<String>) -> Error {
        Error::invalid(self.path, self.name(key), message)
    }

    /// The value of a required field.
    pub fn get(&self, key: &str) -> Result<&'a Value> {
        self.map.get(key).ok_or_else(|| self.error(key, "missing"))
    }

    /// A required finite number.
    pub fn f64(&self, key: &str) -> Result<f64> {
        number(self.path, &self.name(key), self.get(key)?)
    }

    /// A required non-negative integer.
    pub fn u32(&self, key: &str) -> Result<u32> {
        self.get(key)?
            .as_u64()
            .and_then(|v| u32::try_from(v).ok())
            .ok_or_else(|| self.error(key, "expected a non-negative integer"))
    }

    /// A required string.
    pub fn str(&self, key: &str) -> Result<&'a str> {
        self.get(key)?
            .as_str()
            .ok_or_else(|| self.error(key, "expected a string"))
    }

    /// Checks that the `format` tag is `expected` (a versioned format such as `arch3d-rig/1`).
    pub fn expect_format(&self, expected: &str) -> Result<()> {
        let format = self.str("format")?;
        if format != expected {
            return Err(self.error(
                "format",
                format!("unknown version '{format}', expected '{expected}'"),
            ));
        }
        Ok(())
    }

    /// A required array of finite numbers of length `n`.
    pub fn f64_array<const N: usize>(&self, key: &str) -> Result<[f64; N]> {
        let arr = self
            .get(key)?
            .as_array()
            .ok_or_else(|| self.error(key, "expected an array"))?;
        if arr.len() != N {
            return Err(self.error(key, format!("expected {N} numbers, found {}", arr.len())));
        }
        let mut out = [0.0; N];
        for (i, v) in arr.iter().enumerate() {
            out[i] = number(self.path, &format!("{}[{i}]", self.name(key)), v)?;
        }
        Ok(out)
    }

    /// A required nested object; `at` must outlive the result, so the caller keeps the name.
    pub fn object(&self, key: &str, at: &'a str) -> Result<Fields<'a>> {
        match self.get(key)? {
            Value::Object(map) => Ok(Fields {
                path: self.path,
                at,
                map,
            }),
            _ => Err(self.error(key, "expected an object")),
        }
    }
}

/// A finite number at `field`.
pub fn number(path: &Path, field: &str, v: &Value) -> Result<f64> {
    if let Some(s) = v.as_str().and_then(|s| s.strip_prefix(NON_FINITE)) {
        return Err(Error::invalid(
            path,
            field,
            format!("is {s}, expected a finite number"),
        ));
    }
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(Error::invalid(
            path,
            field,
            format!("expected a finite number, found {v}"),
        )),
    }
}
