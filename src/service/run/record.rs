//! `--record`: the input frames the loop consumed and the frames the
//! transmitter sent or saw, handed over through bounded rings and written
//! by a thread of its own as a candump log that `replay` puts back on the
//! same ticks.

use std::io::Write;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use super::handover::{CLASSIC, FD, InputSample};
use super::shared::Counters;
use crate::can::log::{write_fd_frame, write_frame};
use crate::rt;

/// canfd_frame.flags' CANFD_FDF: the frame is CAN FD (linux/can.h).
const CANFD_FDF: u8 = 0x04;

/// The room of each ring of frames for the record writer.
pub(super) const RECORD_RING: usize = 8192;

/// A frame for `--record`: an input consumed (stamped with its tick's
/// time) or an output sent (stamped when sent), and its bus.
#[derive(Clone, Copy, Debug, Default)]
pub struct Recorded {
    pub t_us: u64,
    /// Index into the plan's `buses`.
    pub bus: u8,
    pub id: u32,
    pub extended: bool,
    pub len: u8,
    pub data: [u8; 8],
    /// A CAN FD input frame's payload (`len` bytes of it; `data` unused),
    /// written as candump's `##` line.
    pub fd_data: Option<[u8; FD]>,
    /// Not 0: not a frame but this many input frames of `bus` lost in the
    /// handover to the loop, written as candump's `DROPCOUNT` line (which
    /// `replay` reads as
    /// [`Engine::note_inputs_dropped`](crate::service::engine::Engine::note_inputs_dropped)).
    pub dropped: u64,
    /// Not 0: not a frame but this many frames that could not be handed
    /// to the record writer (its ring was full), written as a `RECORDGAP`
    /// line that `replay` reports: from there the record lacks frames the
    /// run used or sent.
    pub not_recorded: u64,
}

impl Recorded {
    /// Writes the record's line: a candump `-L` frame on `bus`, or for a
    /// handover loss candump -d's own `DROPCOUNT` line (which canplayer
    /// skips), `dropped_total` counting the losses written so far.
    pub fn write(&self, w: &mut impl Write, bus: &str, dropped_total: &mut u64) -> std::io::Result<()> {
        if self.not_recorded > 0 {
            return write_gap(w, self.not_recorded);
        }
        if self.dropped > 0 {
            *dropped_total += self.dropped;
            let s = if self.dropped > 1 { "s" } else { "" };
            return writeln!(
                w,
                "DROPCOUNT: dropped {} CAN frame{s} on '{bus}' socket (total drops {dropped_total})",
                self.dropped
            );
        }
        let len = usize::from(self.len);
        match &self.fd_data {
            // The kernel marks every CAN FD frame CANFD_FDF; bit rate
            // switch and error state are not kept (nothing reads them).
            Some(fd) => write_fd_frame(w, self.t_us, bus, self.id, self.extended, CANFD_FDF, &fd[..len]),
            None => write_frame(w, self.t_us, bus, self.id, self.extended, &self.data[..len]),
        }
    }
}

/// Earlier records `run --record F` keeps at start, as F.1 (the newest)
/// to F.5 (the oldest); the one before F.5 is overwritten.
pub const KEEP_RECORDS: usize = 5;

/// Moves an existing record at `path` to `path.1`, and each earlier one a
/// number up, keeping [`KEEP_RECORDS`]. Nothing to do without a record at
/// `path`.
pub(super) fn keep_earlier(path: &std::path::Path) -> std::io::Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let numbered = |k: usize| {
        let mut name = path.as_os_str().to_owned();
        name.push(format!(".{k}"));
        std::path::PathBuf::from(name)
    };
    for k in (1..KEEP_RECORDS).rev() {
        let from = numbered(k);
        if from.exists() {
            std::fs::rename(&from, numbered(k + 1))?;
        }
    }
    std::fs::rename(path, numbered(1))
}

/// The line of a gap in the record (module `log`'s `RECORDGAP`).
fn write_gap(w: &mut impl Write, n: u64) -> std::io::Result<()> {
    let s = if n > 1 { "s" } else { "" };
    writeln!(w, "RECORDGAP: {n} frame{s} not recorded (the record writer fell behind)")
}

/// The producer end of a record ring. A frame that finds the ring full is
/// counted, never waited for, and the record says so: before the next
/// frame that fits, a gap marker with the count goes in (when there is
/// room for both), and what is still missing when the run ends is written
/// by the writer as a last marker.
pub struct RecordTx {
    ring: rtrb::Producer<Recorded>,
    missing: std::sync::Arc<AtomicU64>,
}

impl RecordTx {
    pub(super) fn new(ring: rtrb::Producer<Recorded>) -> RecordTx {
        RecordTx { ring, missing: std::sync::Arc::new(AtomicU64::new(0)) }
    }

    /// What is missing and not yet marked, for the writer's last marker.
    pub(super) fn missing(&self) -> std::sync::Arc<AtomicU64> {
        self.missing.clone()
    }

    /// Hands `r` to the writer, after the marker of what went missing
    /// before it.
    pub(super) fn push(&mut self, r: Recorded, counters: &Counters) {
        let missing = self.missing.load(Ordering::Relaxed);
        if missing > 0 {
            if self.ring.slots() < 2 {
                self.miss(counters);
                return;
            }
            let gap = Recorded { t_us: r.t_us, bus: r.bus, not_recorded: missing, ..Recorded::default() };
            let _ = self.ring.push(gap);
            self.missing.fetch_sub(missing, Ordering::Relaxed);
        }
        if self.ring.push(r).is_err() {
            self.miss(counters);
        }
    }

    fn miss(&self, counters: &Counters) {
        self.missing.fetch_add(1, Ordering::Relaxed);
        counters.record_ring_full.fetch_add(1, Ordering::Relaxed);
    }
}

/// Hands a frame the loop consumed at the tick of wall time `t_us` to the
/// record writer, if recording; a full ring is counted, never waited for.
pub(super) fn record<const N: usize>(
    rec_tx: &mut Option<RecordTx>,
    t_us: u64,
    bus: u8,
    s: &InputSample<N>,
    counters: &Counters,
) {
    let Some(rec_tx) = rec_tx else { return };
    let mut data = [0u8; 8];
    let mut fd_data = None;
    if N > CLASSIC {
        let mut fd = [0u8; FD];
        fd[..s.payload().len()].copy_from_slice(s.payload());
        fd_data = Some(fd);
    } else {
        data[..s.payload().len()].copy_from_slice(s.payload());
    }
    let r = Recorded {
        t_us,
        bus,
        id: s.id,
        extended: s.extended,
        len: s.len,
        data,
        fd_data,
        ..Recorded::default()
    };
    rec_tx.push(r, counters);
}

/// The writer's ends of the record rings: what the loop consumed, what
/// the transmitter sent or saw, and what each producer could not push and
/// has not marked yet.
pub(super) struct RecordRings {
    pub consumed: rtrb::Consumer<Recorded>,
    pub sent: rtrb::Consumer<Recorded>,
    pub missing: [std::sync::Arc<AtomicU64>; 2],
}

/// The record writer's body: every 20 ms, writes what the loop consumed
/// (`consumed`) and the transmitter sent or saw (`sent`) to `w` in the
/// record's order; once `done` is set, writes the rest and flushes.
/// `path` names the file in the error.
pub(super) fn write_record(
    w: &mut impl Write,
    path: &std::path::Path,
    buses: &[String],
    rings: &mut RecordRings,
    realtime_offset_ns: i128,
    done: &AtomicBool,
) -> Result<(), String> {
    let fail = |e: std::io::Error| format!("{}: cannot write the record: {e}", path.display());
    let mut order = RecordOrder { realtime_offset_ns, ..RecordOrder::default() };
    loop {
        let last = done.load(Ordering::Acquire);
        order.write(w, buses, &mut rings.consumed, &mut rings.sent, last).map_err(fail)?;
        if last {
            // Frames that found the ring full after its last marker: the
            // producers have stopped, so nothing adds to them any more.
            let n: u64 = rings.missing.iter().map(|m| m.swap(0, Ordering::Relaxed)).sum();
            if n > 0 {
                write_gap(w, n).map_err(fail)?;
            }
            return w.flush().map_err(fail);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The record's order. Inputs are stamped with the tick that used them,
/// in tick order; frames the transmitter sent or saw are stamped with
/// their tick or when seen. A replay puts every frame on the tick of its
/// stamp, so a frame written before an input with an earlier stamp would
/// move that input to a later tick. The transmitter's frames are
/// therefore held until the loop has consumed an input at least as late
/// (the loop's stamps only grow), or for at most a second, and every
/// batch is written in time order.
#[derive(Default)]
struct RecordOrder {
    pending: Vec<Recorded>,
    consumed_up_to_us: u64,
    /// CLOCK_REALTIME − CLOCK_MONOTONIC at start, as the stamps use: the
    /// fallback's "now" is the monotonic clock on that scale, so a wall
    /// clock stepped meanwhile changes nothing.
    realtime_offset_ns: i128,
    /// Input frames lost in the handover so far (DROPCOUNT's total).
    dropped_total: u64,
}

impl RecordOrder {
    fn write(
        &mut self,
        w: &mut impl Write,
        buses: &[String],
        consumed: &mut rtrb::Consumer<Recorded>,
        sent: &mut rtrb::Consumer<Recorded>,
        last: bool,
    ) -> std::io::Result<()> {
        // The transmitter's frames first: an output of tick k was pushed
        // after the loop pushed tick k's inputs, so those are then in the
        // same batch whatever preempts this thread between the two pops.
        self.pending.extend(std::iter::from_fn(|| sent.pop().ok()));
        let mut batch: Vec<Recorded> = std::iter::from_fn(|| consumed.pop().ok()).collect();
        if let Some(newest) = batch.iter().map(|r| r.t_us).max() {
            self.consumed_up_to_us = self.consumed_up_to_us.max(newest);
        }
        let wall_us = ((i128::from(rt::clock::now_ns()) + self.realtime_offset_ns).max(0) / 1000) as u64;
        let due = |r: &Recorded| last || r.t_us <= self.consumed_up_to_us || r.t_us + 1_000_000 <= wall_us;
        let (now, later): (Vec<Recorded>, Vec<Recorded>) = self.pending.drain(..).partition(due);
        self.pending = later;
        batch.extend(now);
        batch.sort_by_key(|r| r.t_us);
        for r in &batch {
            let bus = buses.get(usize::from(r.bus)).map_or("?", String::as_str);
            r.write(w, bus, &mut self.dropped_total)?;
        }
        w.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(t_us: u64) -> Recorded {
        Recorded { t_us, id: 0x123, len: 1, data: [t_us as u8, 0, 0, 0, 0, 0, 0, 0], ..Recorded::default() }
    }

    fn text_of(ring: &mut rtrb::Consumer<Recorded>) -> String {
        let mut out = Vec::new();
        let mut total = 0;
        while let Ok(r) = ring.pop() {
            r.write(&mut out, "can0", &mut total).unwrap();
        }
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn a_full_ring_is_marked_before_the_next_frame_that_fits_and_at_the_end() {
        let counters = Counters::default();
        let (ring, mut consumer) = rtrb::RingBuffer::new(4);
        let mut tx = RecordTx::new(ring);
        for t in 0..10 {
            tx.push(frame(t), &counters);
        }
        assert_eq!(counters.record_ring_full.load(Ordering::Relaxed), 6);
        let first = text_of(&mut consumer);
        assert_eq!(first.lines().count(), 4, "{first}");
        // Room again: the marker of the six, then the frame.
        tx.push(frame(10), &counters);
        let next = text_of(&mut consumer);
        let lines: Vec<&str> = next.lines().collect();
        assert_eq!(lines[0], "RECORDGAP: 6 frames not recorded (the record writer fell behind)");
        assert!(lines[1].ends_with("can0 123#0A"), "{next}");
        assert_eq!(tx.missing().load(Ordering::Relaxed), 0);
        // Full again at the end of the run: the writer's last marker.
        for t in 11..20 {
            tx.push(frame(t), &counters);
        }
        let mut out = Vec::new();
        let done = AtomicBool::new(true);
        let (_, sent) = rtrb::RingBuffer::<Recorded>::new(1);
        let none = std::sync::Arc::new(AtomicU64::new(0));
        let mut rings = RecordRings { consumed: consumer, sent, missing: [tx.missing(), none] };
        write_record(&mut out, std::path::Path::new("r.log"), &["can0".to_string()], &mut rings, 0, &done)
            .unwrap();
        let end = String::from_utf8(out).unwrap();
        assert_eq!(end.lines().count(), 5, "{end}");
        assert_eq!(
            end.lines().last(),
            Some("RECORDGAP: 5 frames not recorded (the record writer fell behind)")
        );
    }

    #[test]
    fn a_new_record_keeps_the_earlier_ones_numbered() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("run.log");
        keep_earlier(&f).unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "nothing to keep");
        for start in 0..8 {
            keep_earlier(&f).unwrap();
            std::fs::write(&f, format!("start {start}")).unwrap();
        }
        let read = |k: usize| std::fs::read_to_string(dir.path().join(format!("run.log.{k}"))).ok();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "start 7");
        for k in 1..=KEEP_RECORDS {
            assert_eq!(read(k), Some(format!("start {}", 7 - k)), "run.log.{k}");
        }
        assert_eq!(read(KEEP_RECORDS + 1), None);
    }
}
