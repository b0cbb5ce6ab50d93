//! The daemon's logs, written by a thread of their own, so that no
//! realtime thread ever waits on the journal or on a full standard error.
//!
//! Every thread logs with `tracing` as usual. The subscriber's only layer,
//! [`Deferred`], copies each enabled event (its static metadata and its
//! field values) into a bounded queue with `try_send` and returns: it
//! never blocks. A writer thread on the normal scheduler takes the events
//! from the queue and hands them to the real output, tracing-journald
//! under systemd or tracing-subscriber's text format on standard error,
//! exactly as a synchronous subscriber would have written them. A stalled
//! journal stalls only the writer; once the queue is full the events that
//! do not fit are counted, and the writer logs how many were dropped as
//! soon as it catches up.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use tracing::field::{Field, Visit};
use tracing::{Dispatch, Event, Metadata, Subscriber};
use tracing_subscriber::layer::{Context, Layer};

/// Events waiting for the writer at most; beyond, they are dropped and
/// counted. Enough for a burst of warnings while the journal is slow,
/// small enough that a stalled journal costs little memory.
pub const QUEUE_EVENTS: usize = 1024;

/// The field values one event can carry through the queue; an event with
/// more fields loses the rest (none of the daemon's has more than a few).
const MAX_FIELDS: usize = 32;

/// A field's value as the event recorded it, so that the writer records
/// it again with the same type and the output reads exactly the same.
#[derive(Debug, Clone)]
enum Captured {
    Str(String),
    /// Recorded with `Debug` (messages among them): its text.
    Debug(String),
    I64(i64),
    U64(u64),
    I128(i128),
    U128(u128),
    F64(f64),
    Bool(bool),
}

/// One event on its way to the writer, or a request to flush.
enum Queued {
    Event { meta: &'static Metadata<'static>, values: Vec<Option<Captured>> },
    Flush(SyncSender<()>),
}

/// The non-blocking front of the daemon's logging (module doc).
pub struct Deferred {
    queue: SyncSender<Queued>,
    dropped: Arc<AtomicU64>,
}

/// The handle of the installed logging: its drop counter and its flush.
struct Installed {
    queue: SyncSender<Queued>,
    dropped: Arc<AtomicU64>,
}

static INSTALLED: OnceLock<Installed> = OnceLock::new();

impl Deferred {
    /// The front layer and the writer's end of its queue, of `capacity`
    /// events.
    fn new(capacity: usize) -> (Deferred, Receiver<Queued>) {
        let (queue, rx) = std::sync::mpsc::sync_channel(capacity);
        (Deferred { queue, dropped: Arc::new(AtomicU64::new(0)) }, rx)
    }
}

impl<S: Subscriber> Layer<S> for Deferred {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        let mut values = vec![None; meta.fields().len().min(MAX_FIELDS)];
        event.record(&mut Capture(&mut values));
        match self.queue.try_send(Queued::Event { meta, values }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Records an event's fields into their slots, by field index.
struct Capture<'a>(&'a mut [Option<Captured>]);

impl Capture<'_> {
    fn put(&mut self, field: &Field, value: Captured) {
        if let Some(slot) = self.0.get_mut(field.index()) {
            *slot = Some(value);
        }
    }
}

impl Visit for Capture<'_> {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        self.put(field, Captured::Debug(format!("{value:?}")));
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        self.put(field, Captured::Str(value.to_owned()));
    }
    fn record_i64(&mut self, field: &Field, value: i64) {
        self.put(field, Captured::I64(value));
    }
    fn record_u64(&mut self, field: &Field, value: u64) {
        self.put(field, Captured::U64(value));
    }
    fn record_i128(&mut self, field: &Field, value: i128) {
        self.put(field, Captured::I128(value));
    }
    fn record_u128(&mut self, field: &Field, value: u128) {
        self.put(field, Captured::U128(value));
    }
    fn record_f64(&mut self, field: &Field, value: f64) {
        self.put(field, Captured::F64(value));
    }
    fn record_bool(&mut self, field: &Field, value: bool) {
        self.put(field, Captured::Bool(value));
    }
}

/// Hands one queued event to `sink`, its fields recorded again with the
/// types they were recorded with.
fn replay_event(sink: &Dispatch, meta: &'static Metadata<'static>, values: &[Option<Captured>]) {
    let fields: Vec<Field> = meta.fields().iter().take(MAX_FIELDS).collect();
    let Some(first) = fields.first() else {
        sink.event(&Event::new(meta, &meta.fields().value_set(&[])));
        return;
    };
    // `DisplayValue` of a Debug text records it with `Debug` again and
    // prints it as it was printed: the message, a path, an error.
    let shown: Vec<Option<tracing::field::DisplayValue<&String>>> = values
        .iter()
        .map(|v| match v {
            Some(Captured::Debug(text)) => Some(tracing::field::display(text)),
            _ => None,
        })
        .collect();
    let value = |i: usize| -> Option<&dyn tracing::Value> {
        match values.get(i)?.as_ref()? {
            Captured::Str(s) => Some(s as &dyn tracing::Value),
            Captured::Debug(_) => shown[i].as_ref().map(|d| d as &dyn tracing::Value),
            Captured::I64(v) => Some(v),
            Captured::U64(v) => Some(v),
            Captured::I128(v) => Some(v),
            Captured::U128(v) => Some(v),
            Captured::F64(v) => Some(v),
            Captured::Bool(v) => Some(v),
        }
    };
    // A fixed-size list (what `value_set` takes): the event's fields in
    // order, the rest padded with its first field and no value.
    let list: [(&Field, Option<&dyn tracing::Value>); MAX_FIELDS] =
        std::array::from_fn(|i| match fields.get(i) {
            Some(f) => (f, value(i)),
            None => (first, None),
        });
    sink.event(&Event::new(meta, &meta.fields().value_set(&list)));
}

/// The writer thread's work: every queued event to `sink`, and the count
/// of the dropped ones once there is room to say it.
fn write_events(rx: Receiver<Queued>, dropped: Arc<AtomicU64>, sink: Dispatch) {
    let mut reported = 0;
    for queued in rx {
        match queued {
            Queued::Event { meta, values } => replay_event(&sink, meta, &values),
            Queued::Flush(done) => {
                let _ = done.send(());
            }
        }
        let now = dropped.load(Ordering::Relaxed);
        if now > reported {
            let lost = now - reported;
            reported = now;
            tracing::dispatcher::with_default(&sink, || {
                tracing::warn!(
                    "{lost} log event(s) dropped: the log output was too slow (queue of {QUEUE_EVENTS} full)"
                );
            });
        }
    }
}

/// Installs `output` behind a [`Deferred`] front filtered by `filter`, as
/// the process's global subscriber, and starts the writer thread on the
/// normal scheduler. False if a subscriber was already installed or the
/// thread could not start (logging then goes nowhere, as before).
pub fn install<L>(filter: tracing_subscriber::EnvFilter, output: L) -> bool
where
    L: Layer<tracing_subscriber::Registry> + Send + Sync + 'static,
{
    use tracing_subscriber::prelude::*;
    let (front, rx) = Deferred::new(QUEUE_EVENTS);
    let queue = front.queue.clone();
    let dropped = front.dropped.clone();
    let sink = Dispatch::new(tracing_subscriber::registry().with(output));
    let writer_dropped = dropped.clone();
    let spawned = std::thread::Builder::new()
        .name("epb-log".into())
        .stack_size(crate::rt::thread::HELPER_STACK_BYTES)
        .spawn(move || {
            normal_scheduler();
            write_events(rx, writer_dropped, sink);
        });
    if spawned.is_err() || tracing_subscriber::registry().with(filter).with(front).try_init().is_err() {
        return false;
    }
    INSTALLED.set(Installed { queue, dropped }).is_ok()
}

/// Waits, at most `within`, until the writer has written every event
/// logged before this call: at the end of `run`, so that the last lines
/// and the exit's message come out in order.
pub fn flush(within: Duration) {
    let Some(installed) = INSTALLED.get() else { return };
    let (done, wait) = std::sync::mpsc::sync_channel(1);
    let queue = &installed.queue;
    // Blocking here is what the caller asks for, but never longer than
    // `within`: a queue full behind a stalled journal gives up.
    let deadline = std::time::Instant::now() + within;
    let mut request = Queued::Flush(done);
    loop {
        match queue.try_send(request) {
            Ok(()) => break,
            Err(TrySendError::Full(back)) if std::time::Instant::now() < deadline => {
                request = back;
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(_) => return,
        }
    }
    let _ = wait.recv_timeout(deadline.saturating_duration_since(std::time::Instant::now()));
}

/// Log events dropped so far because the queue was full.
pub fn dropped() -> u64 {
    INSTALLED.get().map_or(0, |i| i.dropped.load(Ordering::Relaxed))
}

/// The calling thread on SCHED_OTHER: the writer must never compete with
/// the realtime threads, whatever policy its creator had.
fn normal_scheduler() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: the calling thread's own handle and a valid sched_param.
    let _ = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::sync::{Condvar, Mutex};

    /// A writer that blocks every write until it is opened, standing for a
    /// stalled journal, and keeps what was written.
    #[derive(Clone, Default)]
    struct Gate {
        state: Arc<(Mutex<GateState>, Condvar)>,
    }

    /// Open or not, and what was written.
    type GateState = (bool, Vec<u8>);

    impl Gate {
        fn open(&self) {
            let (lock, cv) = &*self.state;
            lock.lock().unwrap().0 = true;
            cv.notify_all();
        }
        fn text(&self) -> String {
            String::from_utf8_lossy(&self.state.0.lock().unwrap().1).into_owned()
        }
    }

    impl Write for Gate {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let (lock, cv) = &*self.state;
            let mut s = cv.wait_while(lock.lock().unwrap(), |s| !s.0).unwrap();
            s.1.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// A deferred front over a text output into `gate`, as a local
    /// subscriber, and its writer thread.
    fn deferred_into(gate: &Gate, capacity: usize) -> (Dispatch, Arc<AtomicU64>, SyncSender<Queued>) {
        use tracing_subscriber::prelude::*;
        let (front, rx) = Deferred::new(capacity);
        let (queue, dropped) = (front.queue.clone(), front.dropped.clone());
        let g = gate.clone();
        let output =
            tracing_subscriber::fmt::layer().with_ansi(false).without_time().with_writer(move || g.clone());
        let sink = Dispatch::new(tracing_subscriber::registry().with(output));
        let d = dropped.clone();
        std::thread::spawn(move || write_events(rx, d, sink));
        (Dispatch::new(tracing_subscriber::registry().with(front)), dropped, queue)
    }

    fn flush_local(queue: &SyncSender<Queued>) {
        let (done, wait) = std::sync::mpsc::sync_channel(1);
        queue.send(Queued::Flush(done)).unwrap();
        wait.recv_timeout(Duration::from_secs(30)).expect("the writer flushes");
    }

    #[test]
    fn a_stalled_output_never_blocks_the_thread_that_logs_and_the_loss_is_reported() {
        let gate = Gate::default();
        let (front, dropped, queue) = deferred_into(&gate, 16);
        // 10 000 events while the output is stalled, from a thread that
        // must return: a synchronous subscriber would block it on the
        // first write until the gate opens, which only happens after.
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let logging = std::thread::spawn(move || {
            tracing::dispatcher::with_default(&front, || {
                for k in 0..10_000u32 {
                    tracing::warn!(frame = k, "rejected");
                }
            });
            done_tx.send(()).unwrap();
        });
        let returned = done_rx.recv_timeout(Duration::from_secs(20));
        gate.open();
        logging.join().unwrap();
        assert!(returned.is_ok(), "the logging thread waited on the stalled output");
        // The queue (16) and the event the writer holds got through at
        // most; the rest are counted.
        let lost = dropped.load(Ordering::Relaxed);
        assert!(lost >= 10_000 - 18, "{lost} dropped");
        flush_local(&queue);
        let text = gate.text();
        assert!(text.contains("WARN"), "{text}");
        assert!(text.contains(&format!("{lost} log event(s) dropped")), "{text}");
    }

    #[test]
    fn an_event_reads_as_a_synchronous_subscriber_writes_it() {
        use tracing_subscriber::prelude::*;
        let gate = Gate::default();
        gate.open();
        let (front, _, queue) = deferred_into(&gate, 64);
        let direct = Gate::default();
        direct.open();
        let d = direct.clone();
        let sync = Dispatch::new(tracing_subscriber::registry().with(
            tracing_subscriber::fmt::layer().with_ansi(false).without_time().with_writer(move || d.clone()),
        ));
        let path = std::path::PathBuf::from("/tmp/x y");
        for dispatch in [&front, &sync] {
            tracing::dispatcher::with_default(dispatch, || {
                tracing::info!(
                    count = 3u64,
                    delta = -2i64,
                    ratio = 0.5,
                    ok = true,
                    name = "vcan0",
                    "started {}",
                    7
                );
                tracing::error!(path = ?path, big = 1u128 << 100, "failed: {}", "why");
                tracing::warn!("plain");
            });
        }
        flush_local(&queue);
        assert_eq!(gate.text(), direct.text());
        assert!(
            direct.text().contains("count=3 delta=-2 ratio=0.5 ok=true name=\"vcan0\""),
            "{}",
            direct.text()
        );
    }
}
