//! `vctx serve`: the recognition service over stdin/stdout, a Unix socket or TCP.
//!
//! Requests are answered one at a time (the model is shared); each connection is its own
//! stream with its own stabiliser. The model is saved on `save` requests, at EOF of stdin, and
//! on SIGINT/SIGTERM (after the request being answered, if any); only when it changed.

use std::io::{BufReader, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use vctx::error::{Error, Result};
use vctx::service::{serve_stream, Service};

/// Where requests come from.
pub enum Transport {
    Stdio,
    Socket(PathBuf),
    Listen(String),
}

fn save_on_exit(service: &Mutex<Service>, why: &str) {
    let mut s = service.lock().unwrap_or_else(|e| e.into_inner());
    if s.dirty() {
        match s.save() {
            Ok(p) => eprintln!("vctx serve: {why}: saved {}", p.display()),
            Err(e) => eprintln!("vctx serve: {why}: error: {e}"),
        }
    } else {
        eprintln!("vctx serve: {why}: model unchanged, not saved");
    }
}

pub fn run(service: Service, transport: Transport) -> Result<()> {
    let service = Arc::new(Mutex::new(service));
    let socket = match &transport {
        Transport::Socket(p) => Some(p.clone()),
        _ => None,
    };
    {
        let service = Arc::clone(&service);
        let socket = socket.clone();
        ctrlc::set_handler(move || {
            save_on_exit(&service, "signal");
            if let Some(p) = &socket {
                let _ = std::fs::remove_file(p);
            }
            std::process::exit(0);
        })
        .map_err(|e| {
            Error::invalid(
                "signal handler",
                e,
                "a process that may handle SIGINT/SIGTERM",
            )
        })?;
    }
    match transport {
        Transport::Stdio => {
            let stdin = std::io::stdin();
            let stdout = std::io::stdout();
            let r = serve_stream(&service, stdin.lock(), stdout.lock());
            save_on_exit(&service, "end of input");
            r.map_err(|e| Error::io("<stdin>", e))
        }
        Transport::Listen(addr) => {
            let listener = std::net::TcpListener::bind(&addr)
                .map_err(|e| Error::io(format!("tcp {addr}"), e))?;
            let local = listener
                .local_addr()
                .map_err(|e| Error::io(format!("tcp {addr}"), e))?;
            eprintln!("vctx serve: listening on {local}");
            for conn in listener.incoming() {
                let conn = conn.map_err(|e| Error::io(format!("tcp {addr}"), e))?;
                let service = Arc::clone(&service);
                std::thread::spawn(move || {
                    let reader = match conn.try_clone() {
                        Ok(c) => BufReader::new(c),
                        Err(e) => return eprintln!("vctx serve: connection: {e}"),
                    };
                    if let Err(e) = serve_stream(&service, reader, conn) {
                        eprintln!("vctx serve: connection: {e}");
                    }
                });
            }
            Ok(())
        }
        Transport::Socket(path) => serve_unix(service, path),
    }
}

#[cfg(unix)]
fn serve_unix(service: Arc<Mutex<Service>>, path: PathBuf) -> Result<()> {
    use std::os::unix::fs::FileTypeExt;
    use std::os::unix::net::UnixListener;
    // A socket file left by a killed service is replaced; any other file is not touched.
    if let Ok(meta) = std::fs::symlink_metadata(&path) {
        if meta.file_type().is_socket() {
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        } else {
            return Err(Error::invalid(
                "--socket",
                path.display(),
                "a path that does not exist yet (or a stale socket)",
            ));
        }
    }
    let listener = UnixListener::bind(&path).map_err(|e| Error::io(&path, e))?;
    eprintln!("vctx serve: listening on {}", path.display());
    for conn in listener.incoming() {
        let conn = conn.map_err(|e| Error::io(&path, e))?;
        let service = Arc::clone(&service);
        std::thread::spawn(move || {
            let reader = match conn.try_clone() {
                Ok(c) => BufReader::new(c),
                Err(e) => return eprintln!("vctx serve: connection: {e}"),
            };
            let mut writer = conn;
            if let Err(e) = serve_stream(&service, reader, &mut writer) {
                eprintln!("vctx serve: connection: {e}");
            }
            let _ = writer.flush();
        });
    }
    Ok(())
}

#[cfg(not(unix))]
fn serve_unix(_: Arc<Mutex<Service>>, path: PathBuf) -> Result<()> {
    Err(Error::invalid(
        "--socket",
        path.display(),
        "Unix sockets exist on Unix only; use --listen 127.0.0.1:PORT",
    ))
}
