//! Grey-scale PNG frames: reading 8- and 16-bit files (colour is converted to luma) and writing
//! 8-bit pattern images.

use std::path::Path;

use crate::error::{Error, Result};
use crate::fsutil;

/// A decoded grey image.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Samples, row-major.
    pub pixels: Pixels,
}

/// 8- or 16-bit samples.
#[derive(Debug, Clone, PartialEq)]
pub enum Pixels {
    /// 8 bits per sample.
    U8(Vec<u8>),
    /// 16 bits per sample.
    U16(Vec<u16>),
}

impl GrayImage {
    /// Bits per stored sample (8 or 16).
    pub fn sample_bits(&self) -> u32 {
        match self.pixels {
            Pixels::U8(_) => 8,
            Pixels::U16(_) => 16,
        }
    }
}

/// The most pixels an image may declare (100 megapixels: every camera a scanner uses fits;
/// a header claiming more is refused before anything is decoded).
pub const MAX_IMAGE_PIXELS: u64 = 100_000_000;

/// An error unless a `width` × `height` image fits [`MAX_IMAGE_PIXELS`].
fn check_declared_size(path: &Path, width: u32, height: u32) -> Result<()> {
    if u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS {
        return Err(Error::invalid(
            path,
            "header",
            format!("declares {width}x{height} pixels, more than the {MAX_IMAGE_PIXELS} an image may have"),
        ));
    }
    Ok(())
}

/// A PNG decoder's message for a person: a chunk type it prints as a Rust structure
/// (`ChunkType { type: \u{8f}DAT, critical: true, … }`) becomes its four bytes, quoted.
fn readable(message: &str) -> String {
    let Some(start) = message.find("ChunkType {") else {
        return message.to_string();
    };
    let end = message[start..]
        .find('}')
        .map_or(message.len(), |e| start + e + 1);
    let kind = message[start..end]
        .split("type: ")
        .nth(1)
        .and_then(|t| t.split(',').next())
        .unwrap_or("?");
    format!("{}chunk '{kind}'{}", &message[..start], &message[end..])
}

/// The width and height a PNG or JPEG file's header declares, read without decoding its pixels
/// (so that a frame of the wrong size costs nothing to refuse); errors name the file.
pub fn declared_size(path: &Path) -> Result<(u32, u32)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let size = if is_jpeg(path)? {
        let mut decoder = jpeg_decoder::Decoder::new(std::io::BufReader::new(file));
        decoder
            .read_info()
            .map_err(|e| Error::invalid(path, "header", format!("cannot decode JPEG: {e}")))?;
        let info = decoder
            .info()
            .ok_or_else(|| Error::invalid(path, "header", "JPEG without frame info"))?;
        (u32::from(info.width), u32::from(info.height))
    } else {
        let reader = png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .map_err(|e| {
                Error::invalid(
                    path,
                    "header",
                    format!("cannot decode PNG: {}", readable(&e.to_string())),
                )
            })?;
        (reader.info().width, reader.info().height)
    };
    check_declared_size(path, size.0, size.1)?;
    Ok(size)
}

/// The one size every file's header declares, read without decoding (so a set with one odd
/// image is refused before any is decoded); the error names the first file that differs.
pub fn common_size(files: &[std::path::PathBuf], threads: usize) -> Result<(u32, u32)> {
    let first = files
        .first()
        .ok_or_else(|| Error::Usage("no image files given".into()))?;
    let size = declared_size(first)?;
    let declared = arch3d_kernels::par::map(files, threads, |f| declared_size(f));
    for (file, d) in files.iter().zip(declared) {
        let (w, h) = d?;
        if (w, h) != size {
            return Err(Error::invalid(
                file,
                "size",
                format!(
                    "{w}x{h}, but the first image ({}) is {}x{}",
                    first.display(),
                    size.0,
                    size.1
                ),
            ));
        }
    }
    Ok(size)
}

/// Whether a file starts as a JPEG does (else it is read as PNG).
fn is_jpeg(path: &Path) -> Result<bool> {
    use std::io::Read;
    let mut magic = [0u8; 3];
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    f.read_exact(&mut magic)
        .map_err(|e| Error::invalid(path, "header", format!("too short for an image: {e}")))?;
    Ok(magic == [0xFF, 0xD8, 0xFF])
}

/// Reads a PNG as grey; errors name the file.
pub fn read_png(path: &Path) -> Result<GrayImage> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let bad = |field: &str, e: &dyn std::fmt::Display| {
        Error::invalid(
            path,
            field,
            format!("cannot decode PNG: {}", readable(&e.to_string())),
        )
    };
    // The decoder's own limit: at most 16-bit RGBA at the largest size allowed.
    let limits = png::Limits {
        bytes: (MAX_IMAGE_PIXELS * 8) as usize,
    };
    let mut decoder = png::Decoder::new_with_limits(std::io::BufReader::new(file), limits);
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| bad("header", &e))?;
    check_declared_size(path, reader.info().width, reader.info().height)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| bad("header", &"image too large"))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| bad("image data", &e))?;
    let (w, h) = (info.width, info.height);
    let channels = info.color_type.samples();
    let n = w as usize * h as usize;
    let pixels = match info.bit_depth {
        png::BitDepth::Eight => Pixels::U8(to_gray(
            &buf[..n * channels],
            channels,
            |c| f32::from(c[0]),
            |v| v.round() as u8,
        )),
        png::BitDepth::Sixteen => {
            let samples: Vec<u16> = buf[..n * channels * 2]
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]))
                .collect();
            Pixels::U16(to_gray(
                &samples,
                channels,
                |c| f32::from(c[0]),
                |v| v.round() as u16,
            ))
        }
        other => {
            return Err(Error::invalid(
                path,
                "bit depth",
                format!("unsupported PNG bit depth {other:?}"),
            ))
        }
    };
    Ok(GrayImage {
        width: w,
        height: h,
        pixels,
    })
}

/// Converts interleaved samples with `channels` channels to grey (Rec. 601 luma for colour,
/// alpha ignored).
fn to_gray<T: Copy>(
    s: &[T],
    channels: usize,
    val: impl Fn(&[T]) -> f32,
    back: impl Fn(f32) -> T,
) -> Vec<T> {
    match channels {
        1 => s.to_vec(),
        2 => s.chunks_exact(2).map(|c| c[0]).collect(),
        _ => s
            .chunks_exact(channels)
            .map(|c| back(0.299 * val(&c[0..1]) + 0.587 * val(&c[1..2]) + 0.114 * val(&c[2..3])))
            .collect(),
    }
}

/// Reads a grey image from a PNG or JPEG file (told by its first bytes); errors name the file.
pub fn read_image(path: &Path) -> Result<GrayImage> {
    if is_jpeg(path)? {
        read_jpeg(path)
    } else {
        read_png(path)
    }
}

/// Reads a baseline or progressive JPEG as 8-bit grey (colour through Rec. 601 luma).
pub fn read_jpeg(path: &Path) -> Result<GrayImage> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut decoder = jpeg_decoder::Decoder::new(std::io::BufReader::new(file));
    decoder
        .read_info()
        .map_err(|e| Error::invalid(path, "header", format!("cannot decode JPEG: {e}")))?;
    if let Some(info) = decoder.info() {
        check_declared_size(path, u32::from(info.width), u32::from(info.height))?;
    }
    let pixels = decoder
        .decode()
        .map_err(|e| Error::invalid(path, "image data", format!("cannot decode JPEG: {e}")))?;
    let info = decoder
        .info()
        .ok_or_else(|| Error::invalid(path, "header", "JPEG without frame info"))?;
    let channels = match info.pixel_format {
        jpeg_decoder::PixelFormat::L8 => 1,
        jpeg_decoder::PixelFormat::RGB24 => 3,
        other => {
            return Err(Error::invalid(
                path,
                "pixel format",
                format!("unsupported JPEG pixel format {other:?}"),
            ))
        }
    };
    let gray = to_gray(
        &pixels,
        channels,
        |c| f32::from(c[0]),
        |v| v.round().clamp(0.0, 255.0) as u8,
    );
    Ok(GrayImage {
        width: u32::from(info.width),
        height: u32::from(info.height),
        pixels: Pixels::U8(gray),
    })
}

/// Writes an 8-bit grey PNG atomically.
pub fn write_png_u8(path: &Path, width: u32, height: u32, pixels: &[u8]) -> Result<()> {
    fsutil::write_atomic(path, |w| {
        let mut enc = png::Encoder::new(w, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut writer = enc.write_header().map_err(std::io::Error::other)?;
        writer
            .write_image_data(pixels)
            .map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)
    })
}

/// Writes a grey image atomically as PNG: 8-bit samples as an 8-bit PNG, 16-bit samples (10, 12
/// or 16 significant bits, `bit_depth`) as a 16-bit PNG with an `sBIT` chunk saying how many
/// bits carry signal.
pub fn write_png(path: &Path, image: &GrayImage, bit_depth: u32) -> Result<()> {
    match &image.pixels {
        Pixels::U8(p) => write_png_u8(path, image.width, image.height, p),
        Pixels::U16(p) => fsutil::write_atomic(path, |w| {
            let mut enc = png::Encoder::new(w, image.width, image.height);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            enc.set_compression(png::Compression::Fast);
            let mut writer = enc.write_header().map_err(std::io::Error::other)?;
            writer
                .write_chunk(png::chunk::sBIT, &[bit_depth.clamp(1, 16) as u8])
                .map_err(std::io::Error::other)?;
            let bytes: Vec<u8> = p.iter().flat_map(|v| v.to_be_bytes()).collect();
            writer
                .write_image_data(&bytes)
                .map_err(std::io::Error::other)?;
            writer.finish().map_err(std::io::Error::other)
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_reads_back_and_names_a_truncated_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.png");
        let pixels: Vec<u8> = (0..64 * 32).map(|i| (i * 7 % 256) as u8).collect();
        write_png_u8(&p, 64, 32, &pixels).unwrap();
        let img = read_png(&p).unwrap();
        assert_eq!((img.width, img.height), (64, 32));
        assert_eq!(img.pixels, Pixels::U8(pixels));
        let bytes = std::fs::read(&p).unwrap();
        let t = dir.path().join("truncated.png");
        std::fs::write(&t, &bytes[..bytes.len() / 2]).unwrap();
        let err = read_png(&t).unwrap_err().to_string();
        assert!(
            err.contains("truncated.png") && err.contains("image data"),
            "{err}"
        );
    }
}
