//! Versioned JSON files (`"format": "arch3d-…/N"`) as typed structs: each implements
//! [`Versioned`], is written by [`write`] and read back by [`read`], which checks the tag and
//! names the file and the field of what it refuses. Keys are written in sorted order (through
//! `serde_json::Value`), so that files diff well and a format's bytes do not depend on the
//! order of a struct's fields. Each format is documented in `docs/formats.md`.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::{fsutil, json_fields};

/// The most bytes a versioned JSON file may hold (reports and descriptions are kilobytes to a
/// few megabytes; a larger file is not one of ours).
pub const MAX_JSON_BYTES: u64 = 256 << 20;

/// A struct that is one versioned JSON format.
pub trait Versioned: Serialize + DeserializeOwned {
    /// The `format` tag, such as `arch3d-demo-report/1`.
    const FORMAT: &'static str;
}

/// Writes `value` to `path` atomically, as pretty JSON with sorted keys.
pub fn write<T: Versioned>(path: &Path, value: &T) -> Result<()> {
    let json = serde_json::to_value(value)
        .map_err(|e| Error::Internal(format!("{}: not serialisable: {e}", T::FORMAT)))?;
    if json.get("format").and_then(|f| f.as_str()) != Some(T::FORMAT) {
        return Err(Error::Internal(format!(
            "a {} value without its format tag",
            T::FORMAT
        )));
    }
    fsutil::write_json(path, &json)
}

/// Reads a `T` from `path`: at most [`MAX_JSON_BYTES`], the `format` tag checked first, then
/// every field (an error names the file and, where serde knows it, the field).
pub fn read<T: Versioned>(path: &Path) -> Result<T> {
    let text = fsutil::read_to_string_limited(path, MAX_JSON_BYTES)?;
    let value = json_fields::parse(path, &text)?;
    json_fields::Fields::root(path, &value)?.expect_format(T::FORMAT)?;
    serde_json::from_value(value).map_err(|e| Error::invalid(path, T::FORMAT, e.to_string()))
}

/// A rigid transform as these files write it: `rotation` row-major, `translation` in mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    /// Rotation matrix, rows.
    pub rotation: [[f64; 3]; 3],
    /// Translation, mm.
    pub translation: [f64; 3],
}

impl PoseJson {
    /// The matrix and vector of `t`.
    pub fn of(t: &nalgebra::Isometry3<f64>) -> Self {
        let r = t.rotation.to_rotation_matrix();
        let m = r.matrix();
        let v = t.translation.vector;
        Self {
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation: [v.x, v.y, v.z],
        }
    }

    /// The transform, or what is wrong with it (not a rotation, not finite).
    pub fn to_isometry(&self) -> std::result::Result<nalgebra::Isometry3<f64>, String> {
        crate::rig::isometry_from(
            nalgebra::Matrix3::from_row_slice(&self.rotation.concat()),
            nalgebra::Vector3::from(self.translation),
        )
    }
}

/// A rigid transform as the stage files write it: `rotation_row_major` (nine numbers) and
/// `translation` in mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseRowMajor {
    /// The rotation matrix, row after row.
    pub rotation_row_major: Vec<f64>,
    /// Translation, mm.
    pub translation: [f64; 3],
}

impl PoseRowMajor {
    /// The matrix and vector of `t`.
    pub fn of(t: &nalgebra::Isometry3<f64>) -> Self {
        let PoseJson {
            rotation,
            translation,
        } = PoseJson::of(t);
        Self {
            rotation_row_major: rotation.concat(),
            translation,
        }
    }

    /// The transform, or what is wrong with it (not nine numbers, not a rotation).
    pub fn to_isometry(&self) -> std::result::Result<nalgebra::Isometry3<f64>, String> {
        if self.rotation_row_major.len() != 9 {
            return Err(format!(
                "rotation_row_major has {} numbers, not 9",
                self.rotation_row_major.len()
            ));
        }
        crate::rig::isometry_from(
            nalgebra::Matrix3::from_row_slice(&self.rotation_row_major),
            nalgebra::Vector3::from(self.translation),
        )
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Writes `value`, reads it back, and returns what was read (for each format's own test).
    pub(crate) fn round_trip<T: Versioned>(value: &T) -> T {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("f.json");
        write(&path, value).expect("written");
        read(&path).expect("read back")
    }

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Probe {
        format: String,
        x: f64,
    }
    impl Versioned for Probe {
        const FORMAT: &'static str = "arch3d-probe/1";
    }

    /// Every versioned format the engine writes through [`write`] reads back as it was
    /// (values exactly representable in decimal, so that the comparison is exact).
    #[test]
    fn every_format_reads_back() {
        use crate::report::{Percentiles, TruenessFile, Within};
        let pose = PoseJson {
            rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
            translation: [0.5, -2.25, 40.0],
        };
        let trueness = TruenessFile {
            format: TruenessFile::FORMAT.into(),
            points: 7,
            rms_mm: 0.015625,
            mean_abs_mm: 0.0125,
            mean_signed_mm: -0.001,
            abs_percentiles_mm: Percentiles {
                p50: 0.01,
                p90: 0.03,
                p95: 0.04,
                p99: 0.06,
            },
            within: Within {
                um25: 0.75,
                um50: 0.875,
                um100: 1.0,
            },
            coverage: 0.5,
            alignment: pose,
        };
        assert_eq!(round_trip(&trueness), trueness);
        let deviations = crate::guide::Deviations {
            entry_mm: 0.05,
            apex_mm: 0.06,
            angle_deg: 0.07,
            depth_mm: -0.04,
        };
        let trial = crate::guide::TrialRecord {
            trial: 0,
            seed: 1,
            jaw: "lower".into(),
            fdi: 36,
            deviations,
            model_deviations: deviations,
            ct_registration_mm: 0.04,
            ct_residual_mm: 0.05,
            calibration_rms_mm: [1.2, 0.017],
        };
        let demo = crate::scan::DemoReport {
            format: crate::scan::DemoReport::FORMAT.into(),
            stage: crate::scan::StageRecord {
                calibration: "stage_calibrated.json".into(),
                rms_px: 0.066,
                placement_error_nominal_mm: 0.12,
                placement_error_calibrated_mm: 0.01,
            },
            views: vec![crate::scan::ViewRecord {
                manifest: "view_000/capture.json".into(),
                stage_steps: Some(vec![-5452, 7406]),
                points: 3,
            }],
            points_per_view_total: 3,
            points: 2,
            merge_voxel_mm: 0.05,
            trueness_stage_placement: trueness.clone(),
            trueness_best_fit: trueness.clone(),
            coverage_reference: "truth/seen.ply".into(),
            coverage_of_measurable: 0.25,
            coverage_measurable_reference: "truth/measurable.ply".into(),
            registration: crate::scan::RegistrationRecord {
                pairs_tried: 3,
                pairs_kept: 2,
                rms_mm: 0.004,
                pairs: vec![crate::register::PairRecord {
                    source: 1,
                    target: 0,
                    rms_mm: Some(0.008),
                    overlap: Some(0.4),
                    rejected: None,
                }],
            },
            mesh: crate::scan::MeshRecord {
                files: vec!["arch.stl".into(), "arch.glb".into()],
                vertices: 10,
                triangles: 16,
                voxel_um: 50.0,
                volume_bytes: 4096,
            },
            trueness_mesh: trueness.clone(),
            trueness_mesh_best_fit: trueness.clone(),
            coverage_mesh_of_measurable: 0.5,
            seconds: crate::scan::DemoSeconds {
                calibrate_stage: 9.0,
                simulate: 1.5,
                reconstruct: 2.0,
                register: 1.0,
                fuse: 1.0,
                report: 0.5,
                guide: 0.7,
                total: 6.0,
            },
            compute: "cpu (2 threads)".into(),
            guided_implant: trial.clone(),
        };
        assert_eq!(round_trip(&demo), demo);
        let guide = crate::guide::GuideReport {
            format: crate::guide::GuideReport::FORMAT.into(),
            robot: "sim".into(),
            seed: Some(3),
            summary: Some(crate::guide::Summary::of(std::slice::from_ref(&trial))),
            sources: vec![crate::guide::SourceRow {
                source: "rocker bending".into(),
                summary: crate::guide::Summary::of(std::slice::from_ref(&trial)),
            }],
            trials: vec![trial.clone()],
            guided: vec![crate::guide::GuidedImplant {
                implant: 0,
                fdi: 36,
                entry_arch_mm: [1.0, 2.0, 3.0],
                apex_arch_mm: [1.0, 2.0, -8.0],
                joints: [1.0, -2.0, 95.0, 3.0],
                slide_mm: 71.3,
                model_deviations: trial.deviations,
                truth_deviations: None,
                ct_residual_mm: 0.05,
                log: vec![
                    crate::robot::LogEntry::Command {
                        rod_steps: [1, 2],
                        stage_steps: [3, 4],
                    },
                    crate::robot::LogEntry::Cue {
                        cue: crate::device::DepthCue::Near,
                        to_go_mm: 0.9,
                    },
                    crate::robot::LogEntry::Stop {
                        reason: "test".into(),
                    },
                ],
            }],
        };
        assert_eq!(round_trip(&guide), guide);
        let tips = crate::robot::TipObservationsFile {
            format: crate::robot::TipObservationsFile::FORMAT.into(),
            observations: vec![crate::robot::TipObservation {
                stage_steps: [1, -2],
                encoder_counts: [4000, -12],
                slide_mm: 40.0,
                tip_arch_mm: [1.0, 20.0, -3.0],
            }],
        };
        assert_eq!(round_trip(&tips), tips);
        let landmarks = crate::register::LandmarksFile {
            format: crate::register::LandmarksFile::FORMAT.into(),
            pairs: vec![crate::register::LandmarkPair {
                ct_mm: [1.0, 2.0, 3.0],
                scan_mm: [4.0, 5.0, 6.0],
            }],
        };
        assert_eq!(round_trip(&landmarks), landmarks);
        let patterns = crate::patterns::PatternsListing {
            format: crate::patterns::PatternsListing::FORMAT.into(),
            codec: crate::patterns::Codec::GrayInverse {
                axes: crate::patterns::Axes::Both,
                step: 1,
            },
            projector: crate::patterns::ProjectorSize {
                width: 800,
                height: 600,
            },
            frames: vec!["00-col-gray00.png".into()],
        };
        assert_eq!(round_trip(&patterns), patterns);
        let handeye = crate::calib::handeye::HandEyeFile {
            format: crate::calib::handeye::HandEyeFile::FORMAT.into(),
            model: "A_i X = Z B_i".into(),
            t_world_base: pose,
            t_cam_gripper: pose,
            stations: 12,
            rms_px: 0.25,
            iterations: 9,
        };
        assert_eq!(round_trip(&handeye), handeye);
        let timing = crate::bench::PathTiming {
            device: "cpu (2 threads)".into(),
            kernels: crate::reconstruct::StageTimes {
                decode_s: 0.5,
                triangulate_s: 0.25,
                normals_s: 0.0,
            },
            kernel_points: 10,
            view: crate::reconstruct::StageTimes {
                decode_s: 0.5,
                triangulate_s: 0.5,
                normals_s: 0.125,
            },
            view_total_s: 1.25,
            points: 8,
        };
        let bench = crate::bench::BenchReport::new("c.json".into(), 1024, (0.25, 2), &[timing]);
        assert_eq!(bench.paths[0].kernels.ratio_to_floor, 3.0);
        assert_eq!(round_trip(&bench), bench);
        let sweep = crate::report::SweepReport {
            format: crate::report::SweepReport::FORMAT.into(),
            preset: "modern".into(),
            seed: 1,
            rows: vec![crate::report::SweepRecord {
                effect: "defaults".into(),
                points: 5,
                rms_mm: 0.0078125,
                p95_mm: 0.015625,
                coverage_seen: 0.875,
                coverage_measurable: 0.75,
            }],
        };
        assert_eq!(round_trip(&sweep), sweep);
        let reconstruct = crate::reconstruct::ReconstructReport {
            format: crate::reconstruct::ReconstructReport::FORMAT.into(),
            capture: "c.json".into(),
            rig: "rig.xml".into(),
            codec: "gray-inverse".into(),
            compute: "cpu (2 threads)".into(),
            points: 4,
            cameras: vec![crate::reconstruct::CameraRecord {
                name: "cam0".into(),
                pixels: 16,
                decoded: [("columns".to_string(), 9)].into_iter().collect(),
                points: 4,
            }],
            timings_s: crate::reconstruct::Timings {
                load_frames: 0.5,
                decode: 0.25,
                triangulate: 0.125,
                normals: 0.0,
                write: 0.0625,
                total: 0.9375,
            },
        };
        assert_eq!(round_trip(&reconstruct), reconstruct);
        let corners = crate::calib::CornersFile {
            pattern_inner_corners: [9, 6],
            image_size: [640, 480],
            object_points: "row-major".into(),
            images: [("left01.jpg".to_string(), vec![[244.5, 94.25]])]
                .into_iter()
                .collect(),
        };
        let calibration = crate::calib::CalibrationReport {
            format: crate::calib::CalibrationReport::FORMAT.into(),
            kind: "camera".into(),
            board: crate::calib::camera::BoardRecord {
                cols: 9,
                rows: 6,
                square: 25.0,
            },
            image_size: [640, 480],
            rms_px: 0.1875,
            iterations: 11,
            views: vec![crate::calib::camera::ViewRms {
                name: "left01.jpg".into(),
                rms_px: 0.125,
            }],
            parameters: vec![crate::calib::camera::ParameterRecord {
                name: "fx".into(),
                value: 532.5,
                std_dev: 0.5,
            }],
            worst_corners: vec![crate::calib::camera::WorstCorner {
                view: "left01.jpg".into(),
                corner: 3,
                error_px: 0.75,
            }],
            corners,
        };
        assert_eq!(round_trip(&calibration), calibration);
    }

    #[test]
    fn a_wrong_version_or_field_is_named() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("p.json");
        std::fs::write(&path, r#"{"format": "arch3d-probe/2", "x": 1}"#).expect("write");
        let e = read::<Probe>(&path)
            .expect_err("version 2 refused")
            .to_string();
        assert!(
            e.contains("p.json") && e.contains("format") && e.contains("arch3d-probe/2"),
            "{e}"
        );
        std::fs::write(&path, r#"{"format": "arch3d-probe/1"}"#).expect("write");
        let e = read::<Probe>(&path).expect_err("missing x").to_string();
        assert!(e.contains("p.json") && e.contains("`x`"), "{e}");
        let p = Probe {
            format: Probe::FORMAT.into(),
            x: 0.5,
        };
        assert_eq!(round_trip(&p), p);
    }
}
