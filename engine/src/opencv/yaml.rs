//! The YAML form of FileStorage: the subset OpenCV writes (block maps and sequences, flow
//! sequences, `!!opencv-matrix`).

use std::path::Path;

use super::{matrix, scalar, FsNode};
use crate::error::{Error, Result};

struct Line<'a> {
    number: usize,
    indent: usize,
    text: &'a str,
}

pub(super) fn parse_yaml(path: &Path, text: &str) -> Result<FsNode> {
    let lines: Vec<Line> = text
        .lines()
        .enumerate()
        .filter_map(|(i, raw)| {
            let content = strip_comment(raw);
            let t = content.trim_end();
            let trimmed = t.trim_start();
            if trimmed.is_empty()
                || trimmed.starts_with('%')
                || trimmed == "---"
                || trimmed == "..."
            {
                return None;
            }
            Some(Line {
                number: i + 1,
                indent: t.len() - trimmed.len(),
                text: trimmed,
            })
        })
        .collect();
    let mut pos = 0;
    let node = yaml_block(path, &lines, &mut pos, 0)?;
    if pos < lines.len() {
        return Err(Error::invalid(
            path,
            format!("line {}", lines[pos].number),
            "unexpected indentation",
        ));
    }
    Ok(node)
}

fn strip_comment(line: &str) -> &str {
    let mut in_quote = false;
    for (i, c) in line.char_indices() {
        match c {
            '"' => in_quote = !in_quote,
            '#' if !in_quote => return &line[..i],
            _ => {}
        }
    }
    line
}

fn yaml_block(path: &Path, lines: &[Line], pos: &mut usize, min_indent: usize) -> Result<FsNode> {
    let Some(first) = lines.get(*pos) else {
        return Ok(FsNode::Map(Vec::new()));
    };
    if first.indent < min_indent {
        return Ok(FsNode::Map(Vec::new()));
    }
    let indent = first.indent;
    if first.text.starts_with("- ") || first.text == "-" {
        let mut items = Vec::new();
        while let Some(l) = lines.get(*pos) {
            if l.indent != indent || !(l.text.starts_with("- ") || l.text == "-") {
                break;
            }
            let rest = l.text[1..].trim();
            *pos += 1;
            items.push(if rest.is_empty() {
                yaml_block(path, lines, pos, indent + 1)?
            } else {
                yaml_value(path, lines, pos, rest, l.number, indent + 1)?
            });
        }
        return Ok(FsNode::Seq(items));
    }
    let mut map = Vec::new();
    while let Some(l) = lines.get(*pos) {
        if l.indent < indent {
            break;
        }
        if l.indent > indent {
            return Err(Error::invalid(
                path,
                format!("line {}", l.number),
                "unexpected indentation",
            ));
        }
        let Some((key, rest)) = l.text.split_once(':') else {
            return Err(Error::invalid(
                path,
                format!("line {}", l.number),
                "expected 'key: value'",
            ));
        };
        *pos += 1;
        let key = key.trim().trim_matches('"').to_string();
        let value = yaml_value(path, lines, pos, rest.trim(), l.number, indent + 1)?;
        map.push((key, value));
    }
    Ok(FsNode::Map(map))
}

fn yaml_value(
    path: &Path,
    lines: &[Line],
    pos: &mut usize,
    rest: &str,
    number: usize,
    child_indent: usize,
) -> Result<FsNode> {
    if let Some(tag) = rest.strip_prefix("!!") {
        let node = yaml_block(path, lines, pos, child_indent)?;
        if tag.trim() == "opencv-matrix" {
            let field = |k: &str| -> Result<String> {
                match node.get(k) {
                    Some(FsNode::Int(i)) => Ok(i.to_string()),
                    Some(FsNode::Str(s)) => Ok(s.clone()),
                    _ => Err(Error::invalid(
                        path,
                        format!("line {number}: {k}"),
                        "missing in opencv-matrix",
                    )),
                }
            };
            let data = match node.get("data") {
                Some(FsNode::Seq(items)) => items.clone(),
                _ => {
                    return Err(Error::invalid(
                        path,
                        format!("line {number}: data"),
                        "missing in opencv-matrix",
                    ))
                }
            };
            let toks: Vec<String> = data
                .iter()
                .map(|n| match n {
                    FsNode::Int(i) => i.to_string(),
                    FsNode::Real(r) => r.to_string(),
                    FsNode::Str(s) => s.clone(),
                    _ => String::from("?"),
                })
                .collect();
            return matrix(
                path,
                &format!("line {number}"),
                &field("rows")?,
                &field("cols")?,
                &field("dt")?,
                toks.iter().map(String::as_str),
            );
        }
        return Ok(node);
    }
    if rest.starts_with('[') || rest.starts_with('{') {
        let (open, close) = if rest.starts_with('[') {
            ('[', ']')
        } else {
            ('{', '}')
        };
        let mut text = rest.to_string();
        while depth(&text, open, close) > 0 {
            let Some(l) = lines.get(*pos) else {
                return Err(Error::invalid(
                    path,
                    format!("line {number}"),
                    format!("unclosed '{open}'"),
                ));
            };
            text.push(' ');
            text.push_str(l.text);
            *pos += 1;
        }
        let inner = text.trim().trim_start_matches(open).trim_end_matches(close);
        if open == '[' {
            return Ok(FsNode::Seq(
                inner
                    .split(',')
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .map(scalar)
                    .collect(),
            ));
        }
        let mut map = Vec::new();
        for item in inner.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (k, v) = item.split_once(':').ok_or_else(|| {
                Error::invalid(
                    path,
                    format!("line {number}"),
                    "expected 'key: value' in a flow map",
                )
            })?;
            map.push((k.trim().to_string(), scalar(v)));
        }
        return Ok(FsNode::Map(map));
    }
    if rest.is_empty() {
        return yaml_block(path, lines, pos, child_indent);
    }
    Ok(scalar(rest))
}

fn depth(text: &str, open: char, close: char) -> i32 {
    text.chars().fold(0, |d, c| {
        if c == open {
            d + 1
        } else if c == close {
            d - 1
        } else {
            d
        }
    })
}
