//! The README's examples run: every `$ ...` line of its console blocks is run (in a scratch
//! folder that sees the repository's `data`, `docs` and `tests`), must succeed, and must print
//! what the README shows (`...` stands for text that varies: numbers, the machine's ISA).

mod common;
use std::process::Command;

fn matches(want: &str, got: &str) -> bool {
    let mut pieces = want.split("...");
    let first = pieces.next().unwrap_or("");
    if !got.starts_with(first) {
        return false;
    }
    let mut rest = &got[first.len()..];
    for p in pieces {
        match rest.find(p) {
            Some(i) => rest = &rest[i + p.len()..],
            None => return false,
        }
    }
    true
}

#[test]
fn every_readme_console_example_runs_and_prints_what_it_shows() {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let dir = common::tempdir("readme");
    for name in ["data", "docs", "tests"] {
        std::os::unix::fs::symlink(root.join(name), dir.join(name)).unwrap();
    }
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_vctx"))
        .parent()
        .unwrap()
        .to_path_buf();
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    // (command, expected output lines) of every console block, in order.
    let mut examples: Vec<(String, Vec<String>)> = Vec::new();
    let mut in_console = false;
    for line in readme.lines() {
        if line.starts_with("```") {
            in_console = line == "```console";
            continue;
        }
        if !in_console {
            continue;
        }
        match line.strip_prefix("$ ") {
            Some(cmd) => examples.push((cmd.to_string(), Vec::new())),
            None => examples
                .last_mut()
                .expect("output after a command")
                .1
                .push(line.to_string()),
        }
    }
    assert!(examples.len() >= 8, "{} examples", examples.len());
    // What the machine decides (its ISA, its cores) is written `...`: the examples must hold
    // on an AVX2-only machine as on an AVX-512 one.
    for (cmd, want) in &examples {
        for w in want {
            for word in ["avx512", "avx2", "baseline", "neon", " threads,"] {
                let shown = w.replace("... threads,", "");
                assert!(
                    !shown.contains(word),
                    "{cmd}: the expected line {w:?} names {word:?}, which depends on the machine: write it as ..."
                );
            }
        }
    }
    for (cmd, want) in &examples {
        if cmd.contains("vctx walks") {
            continue; // docs/NOVELTY.md's evaluation: minutes (its parts: src/app/walks.rs tests)
        }
        let out = Command::new("sh")
            .args(["-c", cmd])
            .current_dir(&dir)
            .env("PATH", &path)
            .output()
            .unwrap();
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        );
        assert!(out.status.success(), "{cmd}: {stderr}");
        let got: Vec<&str> = match stdout.trim().is_empty() {
            true => stderr.lines().collect(),
            false => stdout.lines().collect(),
        };
        for (i, w) in want.iter().enumerate() {
            if w == "..." {
                break;
            }
            let g = got.get(i).copied().unwrap_or("");
            assert!(matches(w, g), "{cmd}\n line {i}: want {w:?}\n got {g:?}");
        }
    }
}
