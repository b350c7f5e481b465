//! The service's transports: one stream (stdin/stdout, or a host's own), a Unix socket or TCP.
//! Each connection is a stream of its own on a thread of its own; at most `max_connections` at
//! once (more are told so and closed), each closed after `idle_timeout` seconds of silence.
//! A response is one write (TCP_NODELAY is set, so it leaves at once).

use super::protocol::{self, Line};
use super::Service;
use crate::error::{Error, Result};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Writes one response line with a single write call.
fn respond(out: &mut impl Write, v: &Value) -> std::io::Result<()> {
    let mut line = serde_json::to_vec(v).expect("a JSON value serialises");
    line.push(b'\n');
    out.write_all(&line)?;
    out.flush()
}

/// Whether an I/O error is a read timeout (the connection was idle).
fn timed_out(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

/// Serves one stream of request lines until its end: one response line per request. Blank
/// lines are skipped; lines over the limit, invalid UTF-8 and malformed JSON are answered
/// `ok: false` and the stream goes on. Only the stream's own I/O errors end it early (a read
/// timeout is answered with a last line saying so).
pub fn serve_stream<R: BufRead, W: Write>(
    service: &Arc<Service>,
    mut input: R,
    mut output: W,
) -> std::io::Result<()> {
    let mut stream = service.stream();
    let max = service.limits().max_line_bytes;
    let max_raw = service.limits().max_image_bytes;
    let mut buf = Vec::new();
    loop {
        let line = match protocol::read_line(&mut input, max, &mut buf) {
            Ok(l) => l,
            Err(e) if timed_out(&e) => {
                let secs = service.limits().idle_timeout;
                let _ = respond(
                    &mut output,
                    &json!({"id": null, "ok": false, "error": format!("idle for {secs} s (service.idle_timeout): connection closed")}),
                );
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        let line = match line {
            Line::Eof => return Ok(()),
            Line::TooLong(n) => {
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
            continue;
        }
        let req = match protocol::parse(&line) {
            Ok(r) => r,
            Err(b) => {
                let (id, e) = *b;
                respond(
                    &mut output,
                    &json!({"id": id, "ok": false, "error": e.to_string()}),
                )?;
                continue;
            }
        };
        let n = req.trailing_bytes();
        let raw = if n == 0 {
            None
        } else if n > 2 * max_raw {
            protocol::skip(&mut input, n)?;
            let e = Error::Limit {
                what: "raw frame bytes".into(),
                value: n,
                limit: max_raw,
                key: "service.max_image_bytes".into(),
            };
            respond(
                &mut output,
                &json!({"id": req.id, "ok": false, "error": e.to_string()}),
            )?;
            continue;
        } else {
            Some(protocol::read_bytes(&mut input, n as usize)?)
        };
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
}

/// Serves the connections `accept` yields, each on a thread of its own, within the limits;
/// returns only when `accept` fails (a listener error).
pub fn serve_connections<C: Connection>(
    service: Arc<Service>,
    mut accept: impl FnMut() -> std::io::Result<C>,
) -> Result<()> {
    let slots = Arc::new(Slots {
        open: AtomicUsize::new(0),
        max: service.limits().max_connections as usize,
    });
    let idle = Duration::from_secs_f64(service.limits().idle_timeout);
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
                if let Err(e) = serve_stream(&svc, BufReader::new(conn), writer) {
                    log::info!("connection closed: {e}");
                }
            });
        if let Err(e) = spawned {
            // Out of threads: the client is refused, the service goes on.
            log::warn!("cannot start a connection thread: {e}");
        }
    }
}
