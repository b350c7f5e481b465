//! `vctx serve`: the recognition service over stdin/stdout, a Unix socket or TCP, and
//! `vctx request`, a client that sends request lines and prints the answers.
//!
//! The model is saved on `save` requests, at the end of stdin, and on SIGINT/SIGTERM (within
//! a second, whatever clients do), each time only if it changed; a save that fails is an
//! `ok: false` answer or a non-zero exit, never silent.

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use vctx::config::Config;
use vctx::error::{Error, Result};
use vctx::service::logs::Logs;
use vctx::service::{server, Service};

/// Saves on exit (if changed) and says so (`who`: the command); the exit status tells whether
/// it worked.
pub fn save_on_exit(service: &Service, who: &str, why: &str) -> bool {
    match service.save_if_dirty(Duration::from_millis(800)) {
        Ok(Some(p)) => {
            eprintln!("vctx {who}: {why}: saved {}", p.display());
            true
        }
        Ok(None) => {
            eprintln!("vctx {who}: {why}: model unchanged, not saved");
            true
        }
        Err(e) => {
            eprintln!("vctx {who}: {why}: error: the model was not saved: {e}");
            false
        }
    }
}

/// The service of `vctx serve` and `vctx ros2` (`who`): the model loaded (or, with `create`, a
/// new one), run under its own settings with `--config`'s keys over them.
pub fn open(
    model: Option<PathBuf>,
    create: bool,
    cfg: &Config,
    config_given: bool,
    who: &str,
) -> Result<Arc<Service>> {
    let load = model
        .clone()
        .or_else(|| cfg.files.use_classifier.clone())
        .ok_or_else(|| {
            Error::invalid(
                "--model",
                "missing",
                "a model path (--model, or use_classifier in the configuration)",
            )
        })?;
    if !load.exists() {
        if !create {
            return Err(Error::Model {
                path: load,
                message: "no such model file (a misspelled path?); --create starts a new, empty model there".into(),
            });
        }
        eprintln!(
            "vctx {who}: {} does not exist: starting a new, empty model (saved there on save, at the end of input or on a signal)",
            load.display()
        );
    }
    let m = crate::open_or_create(&load, config_given, cfg)?;
    let save = cfg.files.save_classifier.clone().unwrap_or(load);
    // The model's own classifier, clustering, novelty and stabilisation settings with the keys
    // --config gives over them, key by key; files and service keys only from the operator.
    let settings = match config_given {
        true => cfg.over(&crate::without_files(m.config.clone()))?,
        false => Config {
            service: cfg.service.clone(),
            input: cfg.input.clone(),
            ros2: cfg.ros2.clone(),
            ..crate::without_files(m.config.clone())
        },
    };
    let logs = Logs::open(&settings.files)?;
    Ok(Arc::new(Service::new(m, save, &settings, logs)?))
}

pub fn run(
    model: Option<PathBuf>,
    create: bool,
    cfg: Config,
    config_given: bool,
    socket: Option<PathBuf>,
    listen: Option<String>,
) -> Result<()> {
    let service = open(model, create, &cfg, config_given, "serve")?;
    let (workers, threads) = service.workers();
    eprintln!("vctx serve: {workers} workers x {threads} threads");
    let socket_path = socket.clone();
    {
        let service = Arc::clone(&service);
        ctrlc::set_handler(move || {
            let ok = save_on_exit(&service, "serve", "signal");
            if let Some(p) = &socket_path {
                let _ = std::fs::remove_file(p);
            }
            std::process::exit(if ok { 0 } else { 1 });
        })
        .map_err(|e| {
            Error::invalid(
                "signal handler",
                e,
                "a process that may handle SIGINT/SIGTERM",
            )
        })?;
    }
    match (socket, listen) {
        (None, None) => {
            let stdin = std::io::stdin();
            let stdout = std::io::stdout();
            let r = server::serve_stream(&service, stdin.lock(), stdout.lock());
            let saved = save_on_exit(&service, "serve", "end of input");
            r.map_err(|e| Error::io("<stdin>", e))?;
            if !saved {
                return Err(Error::invalid(
                    "final save",
                    "failed",
                    "a writable model path (the error is above)",
                ));
            }
            Ok(())
        }
        (None, Some(addr)) => {
            let listener = std::net::TcpListener::bind(&addr)
                .map_err(|e| Error::io(format!("tcp {addr}"), e))?;
            let local = listener
                .local_addr()
                .map_err(|e| Error::io(format!("tcp {addr}"), e))?;
            eprintln!("vctx serve: listening on {local}");
            server::serve_connections(service, || listener.accept().map(|(c, _)| c))
        }
        (Some(path), _) => serve_unix(service, path),
    }
}

#[cfg(unix)]
fn serve_unix(service: Arc<Service>, path: PathBuf) -> Result<()> {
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
    server::serve_connections(service, || listener.accept().map(|(c, _)| c))
}

#[cfg(not(unix))]
fn serve_unix(_: Arc<Service>, path: PathBuf) -> Result<()> {
    Err(Error::invalid(
        "--socket",
        path.display(),
        "Unix sockets exist on Unix only; use --listen 127.0.0.1:PORT",
    ))
}

/// Sends each request line (or stdin's lines) and prints each answer line.
pub fn request(
    socket: Option<PathBuf>,
    listen: Option<String>,
    requests: Vec<String>,
) -> Result<()> {
    let lines: Vec<String> = match requests.is_empty() {
        true => std::io::stdin()
            .lock()
            .lines()
            .collect::<std::io::Result<_>>()
            .map_err(|e| Error::io("<stdin>", e))?,
        false => requests,
    };
    let (reader, mut writer): (Box<dyn BufRead>, Box<dyn Write>) = match (&socket, &listen) {
        (_, Some(addr)) => {
            let c = std::net::TcpStream::connect(addr)
                .map_err(|e| Error::io(format!("tcp {addr}"), e))?;
            let _ = c.set_nodelay(true);
            let r = c
                .try_clone()
                .map_err(|e| Error::io(format!("tcp {addr}"), e))?;
            (Box::new(BufReader::new(r)), Box::new(c))
        }
        #[cfg(unix)]
        (Some(p), None) => {
            let c = std::os::unix::net::UnixStream::connect(p).map_err(|e| Error::io(p, e))?;
            let r = c.try_clone().map_err(|e| Error::io(p, e))?;
            (Box::new(BufReader::new(r)), Box::new(c))
        }
        _ => {
            return Err(Error::invalid(
                "request",
                "no service",
                "--socket PATH or --listen ADDR",
            ))
        }
    };
    let mut reader = reader;
    let mut answer = String::new();
    for line in lines.iter().filter(|l| !l.trim().is_empty()) {
        writer
            .write_all(format!("{}\n", line.trim()).as_bytes())
            .map_err(|e| Error::io("<service>", e))?;
        answer.clear();
        let n = reader
            .read_line(&mut answer)
            .map_err(|e| Error::io("<service>", e))?;
        if n == 0 {
            return Err(Error::invalid(
                "request",
                "no answer",
                "a service that answers (it closed the connection)",
            ));
        }
        print!("{answer}");
    }
    Ok(())
}
