//! `vctx scenario`: simulates a behaviour scenario and writes trace.csv and activations.png.

use std::path::{Path, PathBuf};
use vctx::behavior::{simulate, FrameClassifier, ModelFrames, ScenarioConfig, Scripted};
use vctx::error::{Error, Result};
use vctx::Model;

pub struct Args {
    pub config: Option<PathBuf>,
    pub model: Option<PathBuf>,
    pub frames: Option<PathBuf>,
    pub list: Option<PathBuf>,
    pub target: Option<String>,
    pub output: PathBuf,
}

/// Sorted image files of a folder.
fn frames_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(Error::invalid(
            "--frames",
            dir.display(),
            "a folder holding frame images",
        ));
    }
    Ok(v)
}

pub fn run(a: Args) -> Result<()> {
    let mut cfg = match &a.config {
        Some(p) => ScenarioConfig::from_file(p)?,
        None => ScenarioConfig::door(),
    };
    if let Some(t) = &a.target {
        match cfg.recognition.as_mut() {
            Some(r) => r.target = t.clone(),
            None => {
                return Err(Error::invalid(
                    "--target",
                    t,
                    "a scenario with a [recognition] section",
                ))
            }
        }
    }
    let target = cfg
        .recognition
        .as_ref()
        .map_or(String::new(), |r| r.target.clone());
    let mut source: Box<dyn FrameClassifier> = match (&a.model, &a.frames, &a.list) {
        (Some(m), Some(dir), None) => Box::new(ModelFrames::new(Model::load(m)?, frames_in(dir)?)?),
        (Some(m), None, Some(list)) => Box::new(ModelFrames::new(
            Model::load(m)?,
            vctx::app::io::read_list(list)?,
        )?),
        (Some(_), None, None) => {
            return Err(Error::invalid(
                "--model",
                "without frames",
                "--model together with --frames DIR or --list FILE",
            ))
        }
        (Some(_), Some(_), Some(_)) | (None, Some(_), Some(_)) => {
            return Err(Error::invalid(
                "--frames",
                "with --list",
                "one of --frames DIR and --list FILE",
            ))
        }
        (None, Some(_), None) | (None, None, Some(_)) => {
            return Err(Error::invalid(
                "--frames/--list",
                "without --model",
                "frames together with --model M.vctx",
            ))
        }
        (None, None, None) => Box::new(Scripted::new(
            cfg.scenario
                .classes
                .iter()
                .map(|c| (c.t, c.class.clone()))
                .collect(),
            &target,
        )?),
    };
    let trace = simulate(&cfg, source.as_mut())?;
    std::fs::create_dir_all(&a.output).map_err(|e| Error::io(&a.output, e))?;
    let csv = a.output.join("trace.csv");
    let png = a.output.join("activations.png");
    trace.write_csv(&csv)?;
    let title = match &target[..] {
        "" => "vctx scenario: behaviour activations".to_string(),
        t => format!("vctx scenario: behaviour activations (target {t})"),
    };
    vctx::app::plot::trace_png(&png, &title, &trace)?;
    // A summary: when each behaviour first became active.
    for name in &trace.names {
        match trace.first_active(name, 0.5, 0.0) {
            Some(t) => eprintln!("vctx scenario: {name:<20} active at {t:6.2} s"),
            None => eprintln!("vctx scenario: {name:<20} never active"),
        }
    }
    eprintln!(
        "vctx scenario: wrote {} and {}",
        csv.display(),
        png.display()
    );
    Ok(())
}
