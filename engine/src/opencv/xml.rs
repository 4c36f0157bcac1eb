//! The XML form of FileStorage.

use std::path::Path;

use super::{matrix, scalar, FsNode};
use crate::error::{Error, Result};

pub(super) fn parse_xml(path: &Path, text: &str) -> Result<FsNode> {
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| Error::invalid(path, "(xml)", e.to_string()))?;
    let root = doc.root_element();
    if root.tag_name().name() != "opencv_storage" {
        return Err(Error::invalid(
            path,
            root.tag_name().name(),
            "expected <opencv_storage>",
        ));
    }
    xml_node(path, root, "")
}

fn xml_node(path: &Path, el: roxmltree::Node, at: &str) -> Result<FsNode> {
    let children: Vec<_> = el.children().filter(|c| c.is_element()).collect();
    if el.attribute("type_id") == Some("opencv-matrix") {
        let field = |name: &str| -> Result<String> {
            children
                .iter()
                .find(|c| c.tag_name().name() == name)
                .map(|c| c.text().unwrap_or("").trim().to_string())
                .ok_or_else(|| {
                    Error::invalid(path, format!("{at}.{name}"), "missing in opencv-matrix")
                })
        };
        return matrix(
            path,
            at,
            &field("rows")?,
            &field("cols")?,
            &field("dt")?,
            field("data")?.split_whitespace(),
        );
    }
    if children.is_empty() {
        let text = el.text().unwrap_or("").trim();
        let tokens: Vec<&str> = text.split_whitespace().collect();
        return Ok(match tokens.len() {
            0 => FsNode::Str(String::new()),
            1 => scalar(tokens[0]),
            _ if text.starts_with('"') => FsNode::Str(text.trim_matches('"').to_string()),
            _ => FsNode::Seq(tokens.into_iter().map(scalar).collect()),
        });
    }
    if children.iter().all(|c| c.tag_name().name() == "_") {
        let items = children
            .iter()
            .enumerate()
            .map(|(i, c)| xml_node(path, *c, &format!("{at}[{i}]")))
            .collect::<Result<_>>()?;
        return Ok(FsNode::Seq(items));
    }
    let mut map = Vec::new();
    for c in children {
        let name = c.tag_name().name().to_string();
        let sub = if at.is_empty() {
            name.clone()
        } else {
            format!("{at}.{name}")
        };
        map.push((name, xml_node(path, c, &sub)?));
    }
    Ok(FsNode::Map(map))
}
