//! The one parallel helper of arch3d: scoped threads over parts of a slice, in three shapes.
//! A kernel's CPU mirror splits an image into contiguous parts of whole rows when the work is
//! even ([`for_each_part`], [`map`]), or hands out bands from a queue when it is not
//! ([`for_each_queued`]: most of an image is unlit, and the worker that meets the lit part
//! must not hold the others up). Plain `std::thread::scope`: no pool to configure, and the
//! thread count is the caller's (`--threads`).
//!
//! A panic in a worker is a bug; it is propagated to the caller, never turned into a silently
//! missing result.

use std::sync::Mutex;

/// Runs `f(first_index, part)` over `out` split into at most `threads` contiguous parts, each
/// a whole number of `chunk`s (rows of an image, say), one thread per part.
pub fn for_each_part<O: Send>(
    out: &mut [O],
    chunk: usize,
    threads: usize,
    f: impl Fn(usize, &mut [O]) + Sync,
) {
    let chunk = chunk.max(1);
    let part = out.len().div_ceil(threads.max(1)).div_ceil(chunk).max(1) * chunk;
    std::thread::scope(|s| {
        for (i, p) in out.chunks_mut(part).enumerate() {
            let f = &f;
            s.spawn(move || f(i * part, p));
        }
    });
}

/// `f` of every item, on at most `threads` threads over contiguous parts; the results in the
/// items' order.
pub fn map<I: Sync, R: Send>(items: &[I], threads: usize, f: impl Fn(&I) -> R + Sync) -> Vec<R> {
    let part = items.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = items
            .chunks(part)
            .map(|c| {
                let f = &f;
                s.spawn(move || c.iter().map(f).collect::<Vec<R>>())
            })
            .collect();
        let mut out = Vec::with_capacity(items.len());
        for h in handles {
            match h.join() {
                Ok(part) => out.extend(part),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        out
    })
}

/// `f(item, worker)` for every item, one thread per worker, each worker taking the next item
/// from a shared queue until none is left. `workers` hold each thread's state (scratch
/// buffers, what it made); the order in which items are done is not fixed.
pub fn for_each_queued<T: Send, W: Send>(
    items: Vec<T>,
    workers: &mut [W],
    f: impl Fn(T, &mut W) + Sync,
) {
    let queue = Mutex::new(items.into_iter());
    let next = || {
        queue
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .next()
    };
    std::thread::scope(|s| {
        for w in workers.iter_mut() {
            let (f, next) = (&f, &next);
            s.spawn(move || {
                while let Some(item) = next() {
                    f(item, w);
                }
            });
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_cover_every_element_once_in_whole_chunks() {
        for (len, chunk, threads) in [(0, 4, 3), (10, 1, 3), (100, 7, 4), (64, 64, 2), (5, 8, 9)] {
            let mut out = vec![(0usize, usize::MAX); len];
            for_each_part(&mut out, chunk, threads, |first, part| {
                assert_eq!(first % chunk, 0, "a part starts on a chunk");
                for (k, o) in part.iter_mut().enumerate() {
                    *o = (o.0 + 1, first + k);
                }
            });
            for (i, o) in out.iter().enumerate() {
                assert_eq!(*o, (1, i), "len {len}, chunk {chunk}, threads {threads}");
            }
        }
    }

    #[test]
    fn map_keeps_the_order() {
        let items: Vec<u32> = (0..1000).collect();
        for threads in [1, 2, 3, 16] {
            assert_eq!(
                map(&items, threads, |x| x * 2),
                (0..1000).map(|x| x * 2).collect::<Vec<_>>()
            );
        }
        assert!(map(&[] as &[u32], 4, |x| *x).is_empty());
    }

    #[test]
    fn queued_items_are_each_done_once() {
        let mut workers = vec![Vec::new(); 3];
        for_each_queued(
            (0..500).collect(),
            &mut workers,
            |i: usize, w: &mut Vec<usize>| w.push(i),
        );
        let mut done: Vec<usize> = workers.concat();
        done.sort_unstable();
        assert_eq!(done, (0..500).collect::<Vec<_>>());
    }

    #[test]
    #[should_panic(expected = "worker bug")]
    fn a_worker_panic_reaches_the_caller() {
        map(&[1, 2, 3], 2, |x| {
            if *x == 3 {
                panic!("worker bug")
            } else {
                *x
            }
        });
    }
}
