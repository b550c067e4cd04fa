//! Telemetry that leaves the cyclic path without allocating, locking or doing I/O in it.
//!
//! * [`LatencyHistogram`]: a latency histogram (ns) recorded in the loop. Every interval it swaps its
//!   full histogram for an empty one handed back by the writer thread: the boxes travel over
//!   two [`spsc`](crate::spsc) rings per stream (no allocation, no lock, no wake-up: the writer
//!   polls), so the loop only ever does `saturating_record`, a `try_pop` and a `try_push`.
//!   Until 2026-12-24 they were crossbeam channels, whose `try_send` to a parked writer takes
//!   the channel's mutex to wake it, and whose `try_send`/`try_recv` spin while the other side
//!   is inside the slot they need: a SCHED_FIFO loop must wait on neither.
//! * [`HlogWriter`]: the non-real-time thread that writes every interval into a standard
//!   HdrHistogram interval log (`.hlog`, V2 deflate), accumulates the run totals and recycles
//!   the boxes.
//!
//! * [`LastIntervals`]: the percentiles of the last interval of every stream, kept by the
//!   writer thread for a live view (a status publisher reads them; the loop never does).
//!
//! If the writer falls behind, the recorder keeps recording into its current histogram (the
//! interval gets longer); nothing is dropped, and `rotations_skipped` counts it.

use std::fs::File;
use std::io;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

use crate::spsc::{self, Consumer, Producer, TryPop};
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Highest value a histogram tracks: 10 s in ns.
pub const MAX_NS: u64 = 10_000_000_000;

/// A histogram of nanoseconds, 3 significant digits, fixed size (no auto-resize).
pub fn histogram() -> Box<Histogram<u64>> {
    Box::new(Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid bounds"))
}

/// Percentiles of a histogram, in microseconds (the unit of a real-time budget).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub p9999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

impl Percentiles {
    pub fn of(h: &Histogram<u64>) -> Percentiles {
        if h.is_empty() {
            return Percentiles::default();
        }
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
        Percentiles {
            count: h.len(),
            p50_us: us(0.5),
            p90_us: us(0.9),
            p99_us: us(0.99),
            p999_us: us(0.999),
            p9999_us: us(0.9999),
            max_us: h.max() as f64 / 1e3,
            mean_us: h.mean() / 1e3,
        }
    }
}

/// One interval of a stream as the writer received it: CLOCK_MONOTONIC bounds and
/// percentiles.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Interval {
    pub start_ns: u64,
    pub end_ns: u64,
    pub percentiles: Percentiles,
}

/// The last interval of every stream of one [`HlogWriter`], by tag index. Shared between the
/// writer thread and a reader off the cyclic path (a mutex between two non-real-time
/// threads; the loop only ever hands histograms to the writer over its channels).
#[derive(Debug, Default)]
pub struct LastIntervals {
    last: Mutex<Vec<Option<Interval>>>,
}

impl LastIntervals {
    fn new(streams: usize) -> LastIntervals {
        LastIntervals {
            last: Mutex::new(vec![None; streams]),
        }
    }

    fn set(&self, tag: usize, interval: Interval) {
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(slot) = last.get_mut(tag) {
            *slot = Some(interval);
        }
    }

    /// The last interval of stream `tag` with at least one value (`None`: none yet).
    pub fn get(&self, tag: usize) -> Option<Interval> {
        let last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        last.get(tag).copied().flatten()
    }
}

struct Full {
    tag: usize,
    start_ns: u64,
    end_ns: u64,
    hist: Box<Histogram<u64>>,
}

/// One latency stream recorded in the cyclic loop.
pub struct LatencyHistogram {
    tag: usize,
    current: Box<Histogram<u64>>,
    interval_start_ns: u64,
    full: Producer<Full>,
    spare: Consumer<Box<Histogram<u64>>>,
    rotations_skipped: u64,
}

impl LatencyHistogram {
    /// Records one value in ns (values below 1 ns count as 1 ns).
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.current.saturating_record(ns.max(1));
    }

    /// Ends the current interval at `now_ns` if a spare histogram is available. Call it at
    /// the interval boundary from the loop; it never blocks or allocates.
    #[inline]
    pub fn rotate(&mut self, now_ns: u64) {
        match self.spare.try_pop() {
            Ok(spare) => {
                let hist = std::mem::replace(&mut self.current, spare);
                let msg = Full {
                    tag: self.tag,
                    start_ns: self.interval_start_ns,
                    end_ns: now_ns,
                    hist,
                };
                if let Err(back) = self.full.try_push(msg) {
                    // Writer gone or full: keep recording into the old one.
                    let spare = std::mem::replace(&mut self.current, back.hist);
                    drop(spare);
                    self.rotations_skipped += 1;
                } else {
                    self.interval_start_ns = now_ns;
                }
            }
            Err(TryPop::Empty) | Err(TryPop::Disconnected) => self.rotations_skipped += 1,
        }
    }

    pub fn rotations_skipped(&self) -> u64 {
        self.rotations_skipped
    }

    /// Hands the last interval to the writer (waiting for room; call after the loop).
    pub fn finish(mut self, now_ns: u64) {
        let hist = std::mem::replace(
            &mut self.current,
            Box::new(Histogram::new(1).expect("tiny")),
        );
        let _ = self.full.push_waiting(Full {
            tag: self.tag,
            start_ns: self.interval_start_ns,
            end_ns: now_ns,
            hist,
        });
    }
}

/// The writer thread of one process's `.hlog` file.
pub struct HlogWriter {
    tags: Vec<String>,
    thread: Option<JoinHandle<io::Result<Vec<Histogram<u64>>>>>,
    last: Arc<LastIntervals>,
}

/// Spare histograms per stream: how many intervals may be in flight to the writer.
const SPARES: usize = 4;

/// How often the writer thread looks for full intervals (it is never woken by the loop).
const POLL_EVERY: Duration = Duration::from_millis(20);

impl HlogWriter {
    /// Starts the writer for `tags` (one per latency stream) writing `path`; returns it and one
    /// [`LatencyHistogram`] per tag, all preallocated. `start_ns` is the CLOCK_MONOTONIC time of the
    /// run's start (interval timestamps are relative to it).
    pub fn start(
        path: &Path,
        tags: &[&str],
        start_ns: u64,
    ) -> io::Result<(HlogWriter, Vec<LatencyHistogram>)> {
        let file = File::create(path)?;
        let mut recorders = Vec::new();
        let mut fulls = Vec::new();
        let mut thread_spares = Vec::new();
        for (i, _) in tags.iter().enumerate() {
            let (full_tx, full_rx) = spsc::channel::<Full>(SPARES + 1);
            let (tx, rx) = spsc::channel(SPARES + 1);
            for _ in 0..SPARES {
                tx.try_push(histogram())
                    .map_err(|_| io::Error::other("spare ring"))?;
            }
            recorders.push(LatencyHistogram {
                tag: i,
                current: histogram(),
                interval_start_ns: start_ns,
                full: full_tx,
                spare: rx,
                rotations_skipped: 0,
            });
            fulls.push(full_rx);
            thread_spares.push(tx);
        }
        let names: Vec<String> = tags.iter().map(|s| s.to_string()).collect();
        let thread_names = names.clone();
        let last = Arc::new(LastIntervals::new(tags.len()));
        let thread_last = last.clone();
        // SCHED_OTHER whatever the cyclic thread runs at: telemetry never competes with it.
        let thread = crate::rt::spawn_other("hlog-writer", move || {
            // Unbuffered: every interval is on disk as soon as it is written, so a process
            // killed mid-run keeps its histograms up to the last rotation (one a second).
            let mut out = file;
            let mut serializer = V2DeflateSerializer::new();
            let mut totals: Vec<Histogram<u64>> =
                thread_names.iter().map(|_| *histogram()).collect();
            let mut builder = IntervalLogWriterBuilder::new();
            builder.add_comment("hil telemetry: latencies in ns; tags name the stream");
            builder.with_start_time(SystemTime::now());
            let mut log = builder
                .begin_log_with(&mut out, &mut serializer)
                .map_err(io::Error::other)?;
            // Every stream in turn, until every recorder is finished or dropped and its ring
            // read to the end.
            let mut open = vec![true; fulls.len()];
            let mut next = || -> Option<Full> {
                loop {
                    for (ring, open) in fulls.iter().zip(open.iter_mut()) {
                        match ring.try_pop() {
                            Ok(msg) => return Some(msg),
                            Err(TryPop::Disconnected) => *open = false,
                            Err(TryPop::Empty) => {}
                        }
                    }
                    if !open.iter().any(|&o| o) {
                        return None;
                    }
                    std::thread::sleep(POLL_EVERY);
                }
            };
            while let Some(msg) = next() {
                let start = Duration::from_nanos(msg.start_ns.saturating_sub(start_ns));
                let dur = Duration::from_nanos(msg.end_ns.saturating_sub(msg.start_ns));
                let tag = Tag::new(&thread_names[msg.tag]);
                if !msg.hist.is_empty() {
                    thread_last.set(
                        msg.tag,
                        Interval {
                            start_ns: msg.start_ns,
                            end_ns: msg.end_ns,
                            percentiles: Percentiles::of(&msg.hist),
                        },
                    );
                    log.write_histogram(&msg.hist, start, dur, tag)
                        .map_err(io::Error::other)?;
                    totals[msg.tag]
                        .add(&*msg.hist)
                        .map_err(|e| io::Error::other(format!("{e:?}")))?;
                }
                let mut hist = msg.hist;
                hist.reset();
                let _ = thread_spares[msg.tag].try_push(hist);
            }
            drop(log);
            Ok(totals)
        })?;
        Ok((
            HlogWriter {
                tags: names,
                thread: Some(thread),
                last,
            },
            recorders,
        ))
    }

    /// The last interval of every stream, updated by the writer thread as intervals arrive
    /// (index = the stream's position in `tags`).
    pub fn last_intervals(&self) -> Arc<LastIntervals> {
        self.last.clone()
    }

    /// Waits for every recorder to be finished (or dropped) and returns the run totals by tag.
    pub fn finish(self) -> io::Result<Vec<(String, Histogram<u64>)>> {
        let HlogWriter { tags, thread, .. } = self;
        let totals = thread
            .expect("joined once")
            .join()
            .map_err(|_| io::Error::other("hlog writer panicked"))??;
        Ok(tags.into_iter().zip(totals).collect())
    }
}
