//! The CPU path's bands of rows: the workers that take them in turn (each keeping its buffers
//! from view to view), their state, and where a band's decoded axes come from.

use std::time::Instant;

use arch3d_kernels::decode::{self, AxisDecode, BandDecoder, BandScratch};
use arch3d_kernels::triangulate::Decoded;

use super::packing::PACK_BAND_ROWS;
use super::{axes_and_plans, decoded_input, no_columns, StageTimes};
use crate::capture::{CaptureManifest, FrameStack};
use crate::error::Result;
use crate::patterns::Axis;

/// Clears the workers' tallies of a previous pass.
pub(super) fn begin_pass<T>(workers: &mut [BandWorker<BandState, T>]) {
    for w in workers {
        (w.state.decode.seconds, w.state.valid) = (0.0, [0, 0]);
    }
}

/// A CPU band worker's buffers and tallies: the band's decode and range image, and, summed
/// over the bands of one pass, the pixels decoded per axis.
#[derive(Default)]
pub(super) struct BandState {
    pub(super) decode: BandDecode,
    pub(super) image: Vec<[f32; 4]>,
    pub(super) valid: [usize; 2],
}

/// A band worker's decode: the decoder's scratch, the band's decoded axes, and the seconds
/// spent decoding over the bands of one pass.
#[derive(Default)]
pub(super) struct BandDecode {
    scratch: BandScratch,
    decoded: Vec<AxisDecode>,
    seconds: f64,
}

/// Where the CPU path's bands take their decoded columns (and rows) from.
pub(super) enum BandInput<'a> {
    /// Decoded band by band from the frames: the decoder, and the indices of the column and
    /// the row axis among its plans.
    Frames {
        decoder: BandDecoder<'a>,
        col: usize,
        row: Option<usize>,
    },
    /// Decoded already, over the whole image `width` pixels wide, in `decode_s` seconds.
    Whole {
        decoded: Decoded<'a>,
        width: usize,
        decode_s: f64,
    },
}

impl<'a> BandInput<'a> {
    /// The bands' input for `stack` with the codec and decode options of `manifest`: decoded
    /// band by band where a band holds the context rows that every plan reads around a row;
    /// otherwise (Gray codes along the camera's columns, whose scans reach far up and down,
    /// and whose bands would each decode several times their own rows) decoded whole first
    /// into `whole`, on `threads` threads.
    pub(super) fn new(
        stack: &'a FrameStack,
        manifest: &CaptureManifest,
        threads: usize,
        whole: &'a mut Vec<AxisDecode>,
    ) -> Result<Self> {
        let (axes, plans) = axes_and_plans(manifest);
        let position = |want: Axis| axes.iter().position(|a| *a == want);
        let col = position(Axis::Column).ok_or_else(no_columns)?;
        let decoder = BandDecoder::new(&stack.view(), &plans)?;
        if decoder.band_rows() <= PACK_BAND_ROWS {
            return Ok(BandInput::Frames {
                decoder,
                col,
                row: position(Axis::Row),
            });
        }
        let t = Instant::now();
        decode::decode_cpu_into(&stack.view(), &plans, threads, whole)?;
        Ok(BandInput::Whole {
            decoded: decoded_input(&axes, whole)?,
            width: stack.width as usize,
            decode_s: t.elapsed().as_secs_f64(),
        })
    }

    /// The stage times of a pass over bands that took `wall_s` in all. Decoded band by band:
    /// decoding, the workers' time decoding over their number (at most the pass), and
    /// triangulation the rest (with the normals and the packing, so `normals_s` is 0).
    /// Decoded whole: the decode's own time.
    pub(super) fn times<T>(&self, wall_s: f64, workers: &[BandWorker<BandState, T>]) -> StageTimes {
        let decode_s = match self {
            BandInput::Frames { .. } => {
                let decoding: f64 = workers.iter().map(|w| w.state.decode.seconds).sum();
                (decoding / workers.len().max(1) as f64).min(wall_s)
            }
            BandInput::Whole { decode_s, .. } => decode_s.min(wall_s),
        };
        StageTimes {
            decode_s,
            triangulate_s: wall_s - decode_s,
            normals_s: 0.0,
        }
    }

    /// The decoded axes and their names for reports, in the order of [`BandState::valid`].
    pub(super) fn axis_names(&self) -> impl Iterator<Item = (usize, String)> {
        let rows = match self {
            BandInput::Frames { row, .. } => row.is_some(),
            BandInput::Whole { decoded, .. } => decoded.row.is_some(),
        };
        [(0, "columns".to_string()), (1, "rows".to_string())]
            .into_iter()
            .take(1 + usize::from(rows))
    }

    /// Rows `lo..hi` of the image, decoded (from the frames into `d`, which tallies the
    /// seconds taken).
    pub(super) fn band<'s>(
        &'s self,
        (lo, hi): (usize, usize),
        d: &'s mut BandDecode,
    ) -> Decoded<'s> {
        match self {
            BandInput::Whole {
                decoded: whole,
                width,
                ..
            } => {
                let rows = lo * width..hi * width;
                Decoded {
                    col: &whole.col[rows.clone()],
                    col_quality: &whole.col_quality[rows.clone()],
                    row: whole.row.map(|(r, q)| (&r[rows.clone()], &q[rows])),
                }
            }
            BandInput::Frames { decoder, col, row } => {
                let t = Instant::now();
                decoder.decode_rows((lo, hi), &mut d.scratch, &mut d.decoded);
                d.seconds += t.elapsed().as_secs_f64();
                let decoded = &d.decoded;
                Decoded {
                    col: &decoded[*col].coord,
                    col_quality: &decoded[*col].quality,
                    row: row.map(|r| (&decoded[r].coord[..], &decoded[r].quality[..])),
                }
            }
        }
    }
}

/// One worker of [`par_bands`]: its scratch state, and the items of the bands it took, one band
/// after another, with each band's index and range. Kept between calls, so that their memory
/// is reused rather than allocated (and page-faulted) again.
pub(super) struct BandWorker<S, T> {
    pub(super) state: S,
    items: Vec<T>,
    bands: Vec<(usize, std::ops::Range<usize>)>,
}

impl<S: Default, T> Default for BandWorker<S, T> {
    fn default() -> Self {
        BandWorker {
            state: S::default(),
            items: Vec::new(),
            bands: Vec::new(),
        }
    }
}

/// The first `threads` (at least one) of `pool`, made where missing.
pub(super) fn workers<S: Default, T>(
    pool: &mut Vec<BandWorker<S, T>>,
    threads: usize,
) -> &mut [BandWorker<S, T>] {
    let n = threads.max(1);
    if pool.len() < n {
        pool.resize_with(n, BandWorker::default);
    }
    &mut pool[..n]
}

/// `f((r0, r1), state, items)` for every band of `band_rows` rows `r0..r1` of an image of
/// `rows` rows, one thread per worker (each takes the next band from a shared queue, so
/// that one that meets the lit part of the image does not hold the others up); `f` appends
/// the band's items. The items, appended to `out` in band order.
pub(super) fn par_bands<T: Send + Copy, S: Send>(
    rows: usize,
    band_rows: usize,
    workers: &mut [BandWorker<S, T>],
    f: impl Fn((usize, usize), &mut S, &mut Vec<T>) + Sync,
    out: &mut Vec<T>,
) {
    let band_rows = band_rows.max(1);
    let bands = rows.div_ceil(band_rows);
    for w in workers.iter_mut() {
        w.items.clear();
        w.bands.clear();
    }
    arch3d_kernels::par::for_each_queued((0..bands).collect(), workers, |b, w| {
        let start = w.items.len();
        let r0 = b * band_rows;
        f((r0, (r0 + band_rows).min(rows)), &mut w.state, &mut w.items);
        w.bands.push((b, start..w.items.len()));
    });
    let mut order: Vec<(usize, usize)> = workers
        .iter()
        .enumerate()
        .flat_map(|(k, w)| (0..w.bands.len()).map(move |j| (k, j)))
        .collect();
    order.sort_by_key(|&(k, j)| workers[k].bands[j].0);
    out.reserve(workers.iter().map(|w| w.items.len()).sum());
    for (k, j) in order {
        let w = &workers[k];
        out.extend_from_slice(&w.items[w.bands[j].1.clone()]);
    }
}
