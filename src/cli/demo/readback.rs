//! Both ends of the demo's pipeline: [`Keep`] wraps the source and remembers the colour image of
//! every frame it delivered; [`Collector`] reads the outputs back through `mosts::client`, as a
//! planner on the same board would, and pairs them by frame sequence number.
//!
//! Why read back instead of taking the outputs from the pipeline directly: the demo's point is to
//! show what a planner receives (shared memory, headers, flags), so every overlay is drawn from
//! the received samples. Per-frame overlays then need every frame to arrive: the pipeline's
//! lossless handover ends at the publisher, and an iceoryx2 subscriber whose queue is full loses
//! its oldest sample. So the demo closes the loop itself: [`Keep`] lets at most [`MAX_PENDING`]
//! frames be delivered and not yet read back (it waits for the reader before reading the next
//! frame), and the demo's subscriber queues hold [`QUEUE`] samples, more than can ever be
//! outstanding. Memory stays bounded whatever the number of frames.

use std::collections::BTreeMap;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use mosts::client::Client;
use mosts::ingest::{Frame, IngestError, Next, RgbImage, Source, SourceInfo};
use mosts::publish::payload::GroundPlane;
use mosts::publish::services::monotonic_ns;
use mosts::publish::Status;

/// Frames the source may deliver before the reader has read them back.
pub const MAX_PENDING: usize = 8;
/// Subscriber queue of the demo's services (above [`MAX_PENDING`] plus the frames inside the
/// pipeline's slots).
pub const QUEUE: usize = 2 * MAX_PENDING;
/// How long the source waits for the reader before it goes on anyway (a frame the pipeline never
/// published, e.g. a rejected one, is only cleared when a later one is read back).
const READER_TIMEOUT: Duration = Duration::from_secs(5);

/// What the source delivered for one frame.
pub struct Delivered {
    /// Its colour image.
    pub color: RgbImage,
    /// Time the inner source took, ms.
    pub read_ms: f32,
    /// CLOCK_MONOTONIC stamp of the delivery, ns.
    pub delivered_ns: u64,
}

/// Frames delivered and not yet read back, by sequence number.
#[derive(Default)]
pub struct Pending {
    frames: Mutex<BTreeMap<u64, Delivered>>,
    freed: Condvar,
}

impl Pending {
    /// Take frame `seq` and forget older ones (outputs arrive in sequence order, so those were
    /// never published).
    pub fn take(&self, seq: u64) -> Option<Delivered> {
        let Ok(mut m) = self.frames.lock() else {
            return None;
        };
        let d = m.remove(&seq);
        m.retain(|&s, _| s > seq);
        self.freed.notify_all();
        d
    }
}

/// A source that remembers what it delivered, stops after `limit` frames, and waits while
/// [`MAX_PENDING`] frames are not yet read back.
pub struct Keep {
    inner: Box<dyn Source>,
    pending: Arc<Pending>,
    limit: Option<u64>,
    delivered: u64,
    warned: bool,
}

impl Keep {
    /// Wrap `inner`.
    pub fn new(inner: Box<dyn Source>, pending: Arc<Pending>, limit: Option<u64>) -> Self {
        Self {
            inner,
            pending,
            limit,
            delivered: 0,
            warned: false,
        }
    }

    fn wait_for_reader(&mut self) {
        let Ok(mut m) = self.pending.frames.lock() else {
            return;
        };
        let deadline = Instant::now() + READER_TIMEOUT;
        while m.len() >= MAX_PENDING {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                if !self.warned {
                    log::warn!(
                        "demo: {} frames not read back after {} s; going on",
                        m.len(),
                        READER_TIMEOUT.as_secs()
                    );
                    self.warned = true;
                }
                break;
            }
            match self.pending.freed.wait_timeout(m, left) {
                Ok((g, _)) => m = g,
                Err(_) => return,
            }
        }
    }
}

impl Source for Keep {
    fn info(&self) -> &SourceInfo {
        self.inner.info()
    }

    fn next_into(&mut self, frame: &mut Frame) -> Result<Next, IngestError> {
        if self.limit.is_some_and(|n| self.delivered >= n) {
            return Ok(Next::End);
        }
        self.wait_for_reader();
        let t0 = Instant::now();
        let r = self.inner.next_into(frame)?;
        if r == Next::Frame {
            self.delivered += 1;
            let d = Delivered {
                color: frame.color.clone(),
                read_ms: t0.elapsed().as_secs_f32() * 1e3,
                delivered_ns: monotonic_ns(),
            };
            if let Ok(mut m) = self.pending.frames.lock() {
                m.insert(frame.seq, d);
            }
        }
        Ok(r)
    }
}

/// A traversability image as received.
pub struct ImageSample {
    /// `layout::FLAG_*`.
    pub flags: u32,
    /// Capture stamp of the frame, ns.
    pub capture_ns: u64,
    /// CLOCK_MONOTONIC stamp of the send, ns.
    pub publish_ns: u64,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// `layout::CLASS_*` per pixel.
    pub classes: Vec<u8>,
    /// Probability bytes (empty when not published).
    pub prob: Vec<u8>,
    /// Side of the probability map.
    pub prob_side: u32,
}

/// Everything read back for one frame.
pub struct ReadBack {
    /// Frame sequence number.
    pub seq: u64,
    /// The traversability image.
    pub image: ImageSample,
    /// The traversability grid's cells.
    pub grid: Vec<i8>,
    /// The ground plane (absent only when it never arrived).
    pub plane: Option<GroundPlane>,
}

/// The outputs received so far, waiting to be paired by frame.
#[derive(Default)]
pub struct Collector {
    images: BTreeMap<u64, ImageSample>,
    grids: BTreeMap<u64, Vec<i8>>,
    planes: BTreeMap<u64, GroundPlane>,
    /// The newest obstacle grid's cells.
    pub obstacle_grid: Vec<i8>,
    /// The newest status.
    pub status: Option<Status>,
}

impl Collector {
    /// Receive everything queued on the demo's subscribers.
    pub fn drain(&mut self, client: &Client) -> anyhow::Result<()> {
        while let Some(p) = client.ground_plane.receive()? {
            self.planes.insert(p.header.source_frame_id, p);
        }
        while let Some(v) = client.traversability_image.receive()? {
            let h = *v.header();
            let prob = v.probability().map(<[u8]>::to_vec).unwrap_or_default();
            self.images.insert(
                h.header.source_frame_id,
                ImageSample {
                    flags: h.header.status_flags,
                    capture_ns: h.header.capture_ns,
                    publish_ns: h.header.publish_ns,
                    width: h.width,
                    height: h.height,
                    classes: v.classes().to_vec(),
                    prob_side: if prob.is_empty() { 0 } else { h.prob_width },
                    prob,
                },
            );
        }
        while let Some(g) = client.traversability_grid.receive()? {
            self.grids
                .insert(g.header().header.source_frame_id, g.cells().to_vec());
        }
        while let Some(g) = client.obstacle_grid.receive()? {
            self.obstacle_grid.clear();
            self.obstacle_grid.extend_from_slice(g.cells());
        }
        while let Some(s) = client.status.receive()? {
            self.status = Some(s);
        }
        Ok(())
    }

    /// The frames whose image, grid and plane have all arrived, in sequence order; with
    /// `finished` (nothing more will come) also those still missing their plane.
    pub fn complete(&mut self, finished: bool) -> Vec<ReadBack> {
        let mut out = Vec::new();
        while let Some((&seq, _)) = self.images.first_key_value() {
            if !self.grids.contains_key(&seq) || !(finished || self.planes.contains_key(&seq)) {
                if finished {
                    // Its grid never came (a failed send): drop it, go on with the next.
                    self.images.remove(&seq);
                    continue;
                }
                break;
            }
            let (Some(image), Some(grid)) = (self.images.remove(&seq), self.grids.remove(&seq))
            else {
                break;
            };
            let plane = self.planes.remove(&seq);
            self.planes.retain(|&s, _| s > seq);
            self.grids.retain(|&s, _| s > seq);
            out.push(ReadBack {
                seq,
                image,
                grid,
                plane,
            });
        }
        out
    }
}
