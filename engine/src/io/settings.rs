//! `arch3d-viewer-settings/1`: what the viewer remembers between runs (its recent files), in
//! `$XDG_CONFIG_HOME/arch3d/viewer.json` (else `~/.config/arch3d/viewer.json`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::formats::Versioned;

/// The viewer's remembered state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewerSettings {
    /// `arch3d-viewer-settings/1`.
    pub format: String,
    /// Files opened, newest first.
    pub recent: Vec<PathBuf>,
}

impl Versioned for ViewerSettings {
    const FORMAT: &'static str = "arch3d-viewer-settings/1";
}

impl ViewerSettings {
    /// Settings remembering `recent`.
    pub fn new(recent: Vec<PathBuf>) -> Self {
        Self {
            format: Self::FORMAT.into(),
            recent,
        }
    }

    /// Where the settings live, when a home or config folder is known.
    pub fn default_path() -> Option<PathBuf> {
        let config = std::env::var_os("XDG_CONFIG_HOME")
            .map(PathBuf::from)
            .filter(|p| p.is_absolute())
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))?;
        Some(config.join("arch3d").join("viewer.json"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_read_back_and_a_wrong_tag_is_refused() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("viewer.json");
        let s = ViewerSettings::new(vec!["out/demo".into(), "a.stl".into()]);
        crate::formats::write(&path, &s).expect("write");
        let back: ViewerSettings = crate::formats::read(&path).expect("read");
        assert_eq!(back, s);
        std::fs::write(
            &path,
            r#"{"format": "arch3d-viewer-settings/9", "recent": []}"#,
        )
        .expect("write");
        let e = crate::formats::read::<ViewerSettings>(&path)
            .expect_err("wrong tag")
            .to_string();
        assert!(e.contains("viewer.json"), "{e}");
    }
}
