//! A scanner driven through a driver process (`arch3d scan --plugin exec:PROGRAM`): the engine
//! is the JSON-RPC client of the driver (`docs/protocol.md`, "External device drivers"), so a
//! device maker writes a driver in any language. The driver says what it is at `initialize`
//! (projector size, cameras, bit depth, the pattern codec its projector shows and the decoder
//! thresholds), then shows frames, captures them and moves its stage on request.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{json, Value};

use super::{Cameras, Plate, Projector, Stage, StageStatus};
use crate::image::{read_image, write_png_u8, GrayImage};
use crate::patterns::{Codec, DecodeParams};
use crate::rpc::{Client, ClientError};
use crate::{Error, Result};

/// How long a driver may take to answer: every request, and `capture`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriverTimeouts {
    /// Any request but `capture`.
    pub request: Duration,
    /// `capture` (an exposure of every camera, and writing the frames).
    pub capture: Duration,
}

impl Default for DriverTimeouts {
    /// 10 s a request, 30 s a capture: a real driver answers in milliseconds to seconds.
    fn default() -> Self {
        Self {
            request: Duration::from_secs(10),
            capture: Duration::from_secs(30),
        }
    }
}

/// What a driver said it is.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverInfo {
    /// Projector width and height, pixels.
    pub projector_size: (u32, u32),
    /// Camera names, as in the rig.
    pub cameras: Vec<String>,
    /// Bits per sample of its frames.
    pub bit_depth: u32,
    /// The patterns its projector shows.
    pub codec: Codec,
    /// The thresholds they are decoded with.
    pub decode: DecodeParams,
    /// Whether it has a slider stage.
    pub stage: bool,
}

/// A scanner behind a driver process.
pub struct ExternalScanner {
    client: Client,
    info: DriverInfo,
    timeouts: DriverTimeouts,
    /// The codec's frames as PNG files for the driver, with their pixels to tell which is shown.
    patterns: Vec<(PathBuf, String, Vec<u8>)>,
    /// Where a driver without a stage is said to stand: where it was last sent.
    steps: [i64; 2],
}

impl ExternalScanner {
    /// Starts `command` (a shell command line), asks it what it is, and writes its codec's
    /// frames as PNG files into `pattern_dir` (created) for `show` to name.
    pub fn start(command: &str, pattern_dir: &Path, timeouts: DriverTimeouts) -> Result<Self> {
        let mut client = Client::spawn(command).map_err(|e| {
            Error::Device(format!("driver `{command}` could not be started: {e:?}"))
        })?;
        let answer = client
            .call(
                "initialize",
                json!({"engine": {"name": "arch3d", "version": env!("CARGO_PKG_VERSION")}}),
                timeouts.request,
            )
            .map_err(|e| e.into_engine(&client, "initialize"))?;
        let info = parse_info(command, &answer)?;
        std::fs::create_dir_all(pattern_dir).map_err(|e| Error::io(pattern_dir, e))?;
        let (pw, ph) = info.projector_size;
        let mut patterns = Vec::new();
        for i in 0..info.codec.frame_count(pw, ph) {
            let frame = info
                .codec
                .frame(i, pw, ph)
                .ok_or_else(|| Error::Internal(format!("pattern frame {i} out of range")))?;
            let pixels = frame.render(pw, ph);
            let path = pattern_dir.join(format!("{i:02}-{}.png", frame.name));
            write_png_u8(&path, pw, ph, &pixels)?;
            patterns.push((path, frame.name.to_string(), pixels));
        }
        Ok(Self {
            client,
            info,
            timeouts,
            patterns,
            steps: [0, 0],
        })
    }

    /// What the driver said it is.
    pub fn info(&self) -> &DriverInfo {
        &self.info
    }

    /// Asks the driver to shut down and closes it.
    pub fn finish(mut self) -> Result<()> {
        let answered = self
            .client
            .call("shutdown", Value::Null, self.timeouts.request)
            .map_err(|e| e.into_engine(&self.client, "shutdown"));
        self.client.close(Duration::from_secs(2));
        answered.map(|_| ())
    }

    fn call(&mut self, method: &str, params: Value, timeout: Duration) -> Result<Value> {
        self.client
            .call(method, params, timeout)
            .map_err(|e: ClientError| e.into_engine(&self.client, method))
    }

    fn no_stage(&self, what: &str) -> Error {
        Error::Device(format!(
            "driver `{}` has no stage: it cannot {what}",
            self.client.command()
        ))
    }
}

/// The driver's `initialize` answer, checked.
fn parse_info(command: &str, v: &Value) -> Result<DriverInfo> {
    let bad = |field: &str, why: String| {
        Error::Device(format!("driver `{command}`: initialize: {field}: {why}"))
    };
    let size = |k: &str| {
        v.get("projector")
            .and_then(|p| p.get(k))
            .and_then(Value::as_u64)
            .filter(|n| (1..=65_536).contains(n))
            .map(|n| n as u32)
            .ok_or_else(|| {
                bad(
                    &format!("projector.{k}"),
                    "expected a positive pixel count".into(),
                )
            })
    };
    let projector_size = (size("width")?, size("height")?);
    let cameras: Vec<String> = v
        .get("cameras")
        .and_then(Value::as_array)
        .and_then(|a| a.iter().map(|c| c.as_str().map(str::to_string)).collect())
        .filter(|c: &Vec<String>| !c.is_empty())
        .ok_or_else(|| bad("cameras", "expected a list of camera names".into()))?;
    let bit_depth =
        v.get("bit_depth")
            .and_then(Value::as_u64)
            .filter(|b| matches!(b, 8 | 10 | 12 | 16))
            .ok_or_else(|| bad("bit_depth", "expected 8, 10, 12 or 16".into()))? as u32;
    let codec: Codec = serde_json::from_value(v.get("codec").cloned().unwrap_or(Value::Null))
        .map_err(|e| bad("codec", e.to_string()))?;
    codec.validate().map_err(|m| bad("codec", m))?;
    let decode: DecodeParams = match v.get("decode") {
        None | Some(Value::Null) => DecodeParams::default(),
        Some(d) => serde_json::from_value(d.clone()).map_err(|e| bad("decode", e.to_string()))?,
    };
    if let Some((field, why)) = decode.out_of_range() {
        return Err(bad(&format!("decode.{field}"), why));
    }
    let stage = v.get("stage").and_then(Value::as_bool).unwrap_or(false);
    Ok(DriverInfo {
        projector_size,
        cameras,
        bit_depth,
        codec,
        decode,
        stage,
    })
}

impl Projector for ExternalScanner {
    fn projector_size(&self) -> (u32, u32) {
        self.info.projector_size
    }

    fn show(&mut self, pixels: &[u8]) -> Result<()> {
        // The capture loop shows the codec's own frames: which one, the driver is told.
        let index = self
            .patterns
            .iter()
            .position(|(_, _, p)| p.as_slice() == pixels)
            .ok_or_else(|| {
                Error::Internal("a frame that is not one of the driver's codec".into())
            })?;
        let (path, name, _) = &self.patterns[index];
        let params = json!({"frame": index, "name": name, "pattern": path.display().to_string()});
        self.call("show", params, self.timeouts.request).map(|_| ())
    }
}

impl Cameras for ExternalScanner {
    fn camera_names(&self) -> Vec<String> {
        self.info.cameras.clone()
    }

    fn bit_depth(&self) -> u32 {
        self.info.bit_depth
    }

    fn capture(&mut self) -> Result<Vec<GrayImage>> {
        let answer = self.call("capture", Value::Null, self.timeouts.capture)?;
        let command = self.client.command().to_string();
        let files: Vec<PathBuf> = answer
            .get("frames")
            .and_then(Value::as_array)
            .and_then(|a| a.iter().map(|f| f.as_str().map(PathBuf::from)).collect())
            .ok_or_else(|| {
                Error::Device(format!(
                    "driver `{command}`: capture: expected `frames`, a list of image paths"
                ))
            })?;
        if files.len() != self.info.cameras.len() {
            return Err(Error::Device(format!(
                "driver `{command}`: capture: {} frames for {} cameras",
                files.len(),
                self.info.cameras.len()
            )));
        }
        files.iter().map(|f| read_image(f)).collect()
    }
}

impl Stage for ExternalScanner {
    fn start_move(&mut self, target_steps: [i64; 2]) -> Result<()> {
        if !self.info.stage {
            if target_steps != self.steps {
                return Err(self.no_stage("move"));
            }
            return Ok(());
        }
        self.call(
            "stage.move",
            json!({"steps": target_steps}),
            self.timeouts.request,
        )
        .map(|_| ())
    }

    fn status(&mut self) -> Result<StageStatus> {
        if !self.info.stage {
            return Ok(StageStatus {
                steps: self.steps,
                moving: false,
            });
        }
        let v = self.call("stage.status", Value::Null, self.timeouts.request)?;
        let steps = v
            .get("steps")
            .and_then(Value::as_array)
            .and_then(|a| match a.as_slice() {
                [x, y] => Some([x.as_i64()?, y.as_i64()?]),
                _ => None,
            });
        let moving = v.get("moving").and_then(Value::as_bool);
        match (steps, moving) {
            (Some(steps), Some(moving)) => Ok(StageStatus { steps, moving }),
            _ => Err(Error::Device(format!(
                "driver `{}`: stage.status: expected `steps` [x, y] and `moving`",
                self.client.command()
            ))),
        }
    }

    fn set_tilt(&mut self, tilt_rad: f64) -> Result<()> {
        if !self.info.stage {
            return if tilt_rad == 0.0 {
                Ok(())
            } else {
                Err(self.no_stage("tilt its head"))
            };
        }
        self.call(
            "stage.tilt",
            json!({"radians": tilt_rad}),
            self.timeouts.request,
        )
        .map(|_| ())
    }

    fn set_plate(&mut self, plate: Plate) -> Result<()> {
        if !self.info.stage {
            return if plate == Plate::Lower {
                Ok(())
            } else {
                Err(self.no_stage("turn its plate"))
            };
        }
        let name = match plate {
            Plate::Lower => "lower",
            Plate::Upper => "upper",
        };
        self.call("stage.plate", json!({"plate": name}), self.timeouts.request)
            .map(|_| ())
    }
}
