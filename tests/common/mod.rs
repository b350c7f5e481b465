//! Shared helpers of the integration tests.
#![allow(dead_code)]

use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::{Duration, Instant};
use vctx::Plane;

/// Path of a file under tests/data.
pub fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// Parses a committed JSON fixture.
pub fn json(name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(data(name)).expect("fixture exists");
    serde_json::from_str(&text).expect("fixture is JSON")
}

/// A JSON array of numbers as f64.
pub fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// A seeded pseudo-random plane in [0, 1) (splitmix64).
pub fn random_plane(width: usize, height: usize, seed: u64) -> Plane {
    let mut s = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let data = (0..width * height)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect();
    Plane {
        width,
        height,
        data,
    }
}

/// Largest |a − b| / (|b| + floor) over two vectors, with the index where it occurs.
pub fn max_rel_err(a: &[f64], b: &[f64], floor: f64) -> (f64, usize) {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter()
        .zip(b)
        .enumerate()
        .map(|(i, (x, y))| ((x - y).abs() / (y.abs() + floor), i))
        .fold((0.0, 0), |m, v| if v.0 > m.0 { v } else { m })
}

/// A seeded normal/uniform generator (splitmix64, Box-Muller).
pub struct Rng(pub u64);
impl Rng {
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Runs the built `vctx` binary: (success, stdout, stderr).
pub fn vctx(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vctx"))
        .args(args)
        .output()
        .expect("vctx runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The JSON line a `--json` command ends its stdout with.
pub fn last_json(stdout: &str) -> Value {
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("not a JSON last line ({e}): {stdout}"))
}

/// Starts `vctx serve ARGS` with stdin, stdout and stderr piped.
pub fn spawn_serve(args: &[&str]) -> std::process::Child {
    use std::process::Stdio;
    std::process::Command::new(env!("CARGO_BIN_EXE_vctx"))
        .arg("serve")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("vctx serve starts")
}

/// Runs the built `vctx` binary: (exit status, stdout, stderr).
pub fn vctx_status(args: &[&str]) -> (Option<i32>, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vctx"))
        .args(args)
        .output()
        .expect("vctx runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A test's own folder: removed when the test ends, kept (and named on stderr) when it fails,
/// so repeated runs do not fill the temp folder and a failure's files can be looked at.
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.0
    }
}

impl AsRef<std::path::Path> for TempDir {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept for the failure: {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh folder under the system temp folder for one test.
pub fn tempdir(name: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("vctx-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

/// A file of the bundled texture set: tests/data/textures/<split>/<label>/<NN>.png.
pub fn texture(split: &str, label: &str, n: usize) -> String {
    data(&format!("textures/{split}/{label}/{n:02}.png"))
        .display()
        .to_string()
}

/// Trains a model on the bundled texture set (tests/data/textures/train) through the binary.
/// A model of the texture set under the thesis preset (35 features, one sample per image), the
/// small model the service and fault tests count samples and offsets of.
pub fn train_textures(model: &std::path::Path) {
    let labels = data("textures/train").display().to_string();
    let cfg = model.with_extension("thesis.toml");
    std::fs::write(&cfg, "preset = \"thesis\"\n").unwrap();
    let (ok, _, err) = vctx(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--labels",
        &labels,
        "--model",
        model.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
}

/// Sends lines on stdin (then EOF) and returns the responses and the exit status.
pub fn serve_stdin(args: &[&str], input: &[u8]) -> (Vec<Value>, bool, String) {
    let mut child = spawn_serve(args);
    child.stdin.take().unwrap().write_all(input).unwrap();
    let out = child.wait_with_output().unwrap();
    let resp = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect();
    (
        resp,
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

pub fn trained(name: &str) -> (TempDir, PathBuf) {
    let d = tempdir(name);
    let m = d.join("m.vctx");
    train_textures(&m);
    (d, m)
}

/// The address a `--listen 127.0.0.1:0` service prints.
pub fn address(child: &mut Child) -> String {
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while !line.contains("listening on") {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "serve ended");
    }
    // Keep draining stderr so the service never blocks on it.
    std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
    line.trim().rsplit(' ').next().unwrap().to_string()
}

pub fn ask(conn: &mut std::net::TcpStream, req: &Value) -> Value {
    writeln!(conn, "{req}").unwrap();
    let mut r = BufReader::new(conn.try_clone().unwrap());
    let mut line = String::new();
    r.read_line(&mut line).unwrap();
    serde_json::from_str(&line).unwrap_or_else(|e| panic!("{line:?}: {e}"))
}

pub fn term(child: &mut Child) -> Duration {
    let t = Instant::now();
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let st = child.wait().unwrap();
    assert!(st.success(), "{st:?}");
    t.elapsed()
}
