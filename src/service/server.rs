//! The service's transports: one stream (stdin/stdout, or a host's own), a Unix socket or TCP.
//! Each connection is a stream of its own on a thread of its own; at most `max_connections` at
//! once (more are answered one error line and closed). A connection is closed when it stays
//! silent for `idle_timeout` seconds before a request, or when a request, once its first byte
//! has come, does not arrive whole (line and raw bytes) within `request_timeout` seconds: a
//! client that sends a byte at a time holds its slot for at most that long. A response is one
//! write (TCP_NODELAY is set, so it leaves at once).

use super::protocol::{self, Line};
use super::Service;
use crate::error::Error;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Writes one response line with a single write call.
fn respond(out: &mut impl Write, v: &Value) -> std::io::Result<()> {
    let mut line = serde_json::to_vec(v).expect("a JSON value serialises");
    line.push(b'\n');
    out.write_all(&line)?;
    out.flush()
}

/// Whether an I/O error is a read timeout (the connection was idle, or a request too slow).
fn timed_out(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

/// A connection's reads under its two deadlines (module docs): before a request's first byte
/// the idle timeout, from then on what is left of the request's deadline. The connection's
/// read timeout is set to the time left before each read.
struct Timed<C> {
    conn: C,
    idle: Duration,
    request: Duration,
    /// When the request being read must be complete (None between requests).
    deadline: Option<Instant>,
    /// The read timeout set on the connection now.
    set: Option<Duration>,
}

impl<C: Connection> Timed<C> {
    /// A request was read whole: the next one's deadline starts with its first byte (now,
    /// when `pending` bytes of it are already buffered).
    fn request_done(&mut self, pending: bool) {
        self.deadline = pending.then(|| Instant::now() + self.request);
    }

    fn timeout_error(&self) -> std::io::Error {
        let (what, key, secs) = match self.deadline {
            None => ("idle", "idle_timeout", self.idle),
            Some(_) => (
                "a request did not arrive whole within",
                "request_timeout",
                self.request,
            ),
        };
        std::io::Error::new(
            std::io::ErrorKind::TimedOut,
            format!("{what} {} s (service.{key})", secs.as_secs_f64()),
        )
    }
}

impl<C: Connection> Read for Timed<C> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let left = match self.deadline {
            None => self.idle,
            Some(d) => match d.checked_duration_since(Instant::now()) {
                Some(t) if !t.is_zero() => t,
                _ => return Err(self.timeout_error()),
            },
        };
        // Whole milliseconds, rounded up: fewer system calls, never a zero (no) timeout.
        let left = Duration::from_millis((left.as_micros() as u64).div_ceil(1000).max(1));
        if self.set != Some(left) {
            self.conn.read_timeout(left)?;
            self.set = Some(left);
        }
        match self.conn.read(buf) {
            Ok(n) => {
                if n > 0 && self.deadline.is_none() {
                    self.deadline = Some(Instant::now() + self.request);
                }
                Ok(n)
            }
            Err(e) if timed_out(&e) => Err(self.timeout_error()),
            Err(e) => Err(e),
        }
    }
}

/// Serves one stream of request lines until its end: one response line per request. Blank
/// lines are skipped; lines over the limit, invalid UTF-8 and malformed JSON are answered
/// `ok: false` and the stream goes on. Only the stream's own I/O errors end it early (a read
/// timeout is answered with a last line saying so).
pub fn serve_stream<R: BufRead, W: Write>(
    service: &Arc<Service>,
    input: R,
    output: W,
) -> std::io::Result<()> {
    serve_requests(service, input, output, |_| {})
}

/// [`serve_stream`], calling `read_done` each time a request has been read whole.
fn serve_requests<R: BufRead, W: Write>(
    service: &Arc<Service>,
    mut input: R,
    mut output: W,
    mut read_done: impl FnMut(&mut R),
) -> std::io::Result<()> {
    let mut stream = service.stream();
    let max = service.limits().max_line_bytes;
    let max_raw = service.image_limits().max_bytes;
    let mut buf = Vec::new();
    let closed = |output: &mut W, e: &std::io::Error| {
        let _ = respond(
            output,
            &json!({"id": null, "ok": false, "error": format!("{e}: connection closed")}),
        );
    };
    loop {
        let line = match protocol::read_line(&mut input, max, &mut buf) {
            Ok(l) => l,
            Err(e) if timed_out(&e) => {
                closed(&mut output, &e);
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        let line = match line {
            Line::Eof => return Ok(()),
            Line::TooLong(n) => {
                read_done(&mut input);
                let e = protocol::too_long(n, max);
                respond(
                    &mut output,
                    &json!({"id": null, "ok": false, "error": e.to_string()}),
                )?;
                continue;
            }
            Line::Bytes(b) => b,
        };
        if line.iter().all(u8::is_ascii_whitespace) {
            read_done(&mut input);
            continue;
        }
        let req = match protocol::parse(&line) {
            Ok(r) => r,
            Err(b) => {
                read_done(&mut input);
                let (id, e) = *b;
                respond(
                    &mut output,
                    &json!({"id": id, "ok": false, "error": e.to_string()}),
                )?;
                continue;
            }
        };
        let n = req.trailing_bytes();
        // Raw bytes that do not fit the frame, or the limit, are refused before they are
        // read, and skipped: the stream stays in step.
        let raw = match req.check_raw(max_raw) {
            Err(e) => {
                if let Err(io) = protocol::skip(&mut input, n) {
                    if timed_out(&io) {
                        closed(&mut output, &io);
                        return Ok(());
                    }
                    return Err(io);
                }
                read_done(&mut input);
                respond(
                    &mut output,
                    &json!({"id": req.id, "ok": false, "error": e.to_string()}),
                )?;
                continue;
            }
            Ok(()) if n == 0 => None,
            Ok(()) => match protocol::read_bytes(&mut input, n as usize) {
                Ok(b) => Some(b),
                Err(e) if timed_out(&e) => {
                    closed(&mut output, &e);
                    return Ok(());
                }
                Err(e) => return Err(e),
            },
        };
        read_done(&mut input);
        let resp = service.handle(req, raw, &mut stream);
        respond(&mut output, &resp)?;
    }
}

/// Counts the open connections; a slot is given back when its guard drops.
struct Slots {
    open: AtomicUsize,
    max: usize,
}

struct Slot(Arc<Slots>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.open.fetch_sub(1, Ordering::SeqCst);
    }
}

impl Slots {
    fn take(self: &Arc<Self>) -> Option<Slot> {
        let mut cur = self.open.load(Ordering::SeqCst);
        loop {
            if cur >= self.max {
                return None;
            }
            match self
                .open
                .compare_exchange(cur, cur + 1, Ordering::SeqCst, Ordering::SeqCst)
            {
                Ok(_) => return Some(Slot(Arc::clone(self))),
                Err(now) => cur = now,
            }
        }
    }
}

/// A connection, whatever the socket type.
pub trait Connection: std::io::Read + Write + Send + 'static {
    /// A second handle for writing.
    fn try_clone_box(&self) -> std::io::Result<Box<dyn Write + Send>>;
    /// Sets the read and write timeouts.
    fn timeouts(&self, idle: Duration) -> std::io::Result<()>;
    /// Sets the read timeout alone.
    fn read_timeout(&self, t: Duration) -> std::io::Result<()>;
}

impl Connection for std::net::TcpStream {
    fn try_clone_box(&self) -> std::io::Result<Box<dyn Write + Send>> {
        Ok(Box::new(self.try_clone()?))
    }
    fn timeouts(&self, idle: Duration) -> std::io::Result<()> {
        self.set_nodelay(true)?;
        self.set_read_timeout(Some(idle))?;
        self.set_write_timeout(Some(idle))
    }
    fn read_timeout(&self, t: Duration) -> std::io::Result<()> {
        self.set_read_timeout(Some(t))
    }
}

#[cfg(unix)]
impl Connection for std::os::unix::net::UnixStream {
    fn try_clone_box(&self) -> std::io::Result<Box<dyn Write + Send>> {
        Ok(Box::new(self.try_clone()?))
    }
    fn timeouts(&self, idle: Duration) -> std::io::Result<()> {
        self.set_read_timeout(Some(idle))?;
        self.set_write_timeout(Some(idle))
    }
    fn read_timeout(&self, t: Duration) -> std::io::Result<()> {
        self.set_read_timeout(Some(t))
    }
}

/// Serves the connections `accept` yields, each on a thread of its own, within the limits;
/// returns only when `accept` fails (a listener error).
pub fn serve_connections<C: Connection>(
    service: Arc<Service>,
    mut accept: impl FnMut() -> std::io::Result<C>,
) -> crate::error::Result<()> {
    let slots = Arc::new(Slots {
        open: AtomicUsize::new(0),
        max: service.limits().max_connections as usize,
    });
    let (idle, request) = (service.limits().idle(), service.limits().request_deadline());
    loop {
        let mut conn = match accept() {
            Ok(c) => c,
            // A client that went away between connect and accept, or a transient shortage of
            // descriptors: the listener goes on.
            Err(e) => {
                log::warn!("accept: {e}");
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
        };
        let Some(slot) = slots.take() else {
            let e = Error::Limit {
                what: "open connections".into(),
                value: slots.max as u64 + 1,
                limit: slots.max as u64,
                key: "service.max_connections".into(),
            };
            let _ = conn.timeouts(Duration::from_secs(1));
            let _ = respond(
                &mut conn,
                &json!({"id": null, "ok": false, "error": e.to_string()}),
            );
            continue;
        };
        if let Err(e) = conn.timeouts(idle) {
            log::warn!("connection: {e}");
            continue;
        }
        let writer = match conn.try_clone_box() {
            Ok(w) => w,
            Err(e) => {
                log::warn!("connection: {e}");
                continue;
            }
        };
        let svc = Arc::clone(&service);
        let spawned = std::thread::Builder::new()
            .name("vctx-conn".into())
            .spawn(move || {
                let _slot = slot;
                let timed = Timed {
                    conn,
                    idle,
                    request,
                    deadline: None,
                    set: Some(idle),
                };
                let done = |r: &mut BufReader<Timed<C>>| {
                    let pending = !r.buffer().is_empty();
                    r.get_mut().request_done(pending);
                };
                if let Err(e) = serve_requests(&svc, BufReader::new(timed), writer, done) {
                    log::info!("connection closed: {e}");
                }
            });
        if let Err(e) = spawned {
            // Out of threads: the client is refused, the service goes on.
            log::warn!("cannot start a connection thread: {e}");
        }
    }
}
