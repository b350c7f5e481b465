//! `vctx cluster`: on-line unsupervised learning over images in the given order (SPEC §5,
//! §5.1), through [`vctx::Clusterer`]. Every image's final decision is written, so frames of a
//! novelty run show the class the run founded (status `founded`) or `novel` when it ended
//! too soon, and the frames of a class later merged into an older one name that class
//! (status `merged` for the frames that founded it or were trained into it as extra).

use std::path::{Path, PathBuf};
use vctx::app::dataset::extract_flagged;
use vctx::app::io::{self, Output};
use vctx::classify::{record, Clusterer, Decided, Status};
use vctx::error::Result;
use vctx::service::logs::Logs;
use vctx::{Backend, Config, Extractor, Model};

/// Clusters `images` into `model` under `cfg` (saved to `model_path` at the end), writing the
/// CSV `path,class,new,status,distance,novelty,threshold,d_<class>...` to `output` (stdout
/// when None; `novelty` and `threshold` are the frame's T² and τ under `--border novelty`,
/// empty otherwise).
pub fn run(
    mut model: Model,
    model_path: &Path,
    cfg: &Config,
    extra: usize,
    images: &[PathBuf],
    output: Option<&Path>,
    threads: usize,
) -> Result<()> {
    let mut ex = Extractor::new(&model.config.features, Backend::Cpu, threads)?;
    let (feats, degenerate) = extract_flagged(&mut ex, images, "cluster", 0)?;
    let mut logs = Logs::open(&cfg.files)?;
    let mut clusterer = Clusterer::new(cfg.cluster.clone(), cfg.novelty.clone(), extra)?;
    let mut rows: Vec<Option<Decided<usize>>> = vec![None; images.len()];
    // A frame's decision is logged once it is final (a pending frame when its run resolves).
    let mut record = |d: Decided<usize>, model: &Model, logs: &mut Logs| -> Result<()> {
        if d.status != Status::Pending {
            let names = model.class_names();
            let class = d.class.map_or("", |k| names[k].as_str());
            let source = images[d.id].display().to_string();
            let mode = match d.status {
                Status::Extra => "cluster_extra",
                Status::Novel => "cluster_novel",
                Status::Capped => "cluster_capped",
                Status::Degenerate => "cluster_degenerate",
                _ => "cluster",
            };
            logs.distances(&source, &names, &d.distances)?;
            logs.decision(mode, &source, class, d.new, d.distance)?;
        }
        // A merge rewrites the earlier frames of the merged class (the log keeps them as
        // they were decided).
        record(&mut rows, d);
        Ok(())
    };
    for (i, ((p, mut x), flat)) in images.iter().zip(feats).zip(degenerate).enumerate() {
        let name = p.display().to_string();
        let x = x.remove(0);
        logs.features(&name, &x)?;
        if flat {
            let d = clusterer.degenerate(&mut model, i, &x, &name)?;
            record(d, &model, &mut logs)?;
            continue;
        }
        for d in clusterer.push(&mut model, i, x, &name)? {
            record(d, &model, &mut logs)?;
        }
    }
    for d in clusterer.finish() {
        record(d, &model, &mut logs)?;
    }
    let names = model.class_names();
    let mut text = String::from("path,class,new,status,distance,novelty,threshold");
    for n in &names {
        text.push_str(&format!(",d_{}", io::csv_field(n)));
    }
    text.push('\n');
    let cell = |v: f64| match v.is_finite() {
        true => io::fmt_f64(v),
        false => String::new(),
    };
    for (p, r) in images.iter().zip(&rows) {
        let r = r.as_ref().expect("every frame is decided by the end");
        let class = r.class.map_or("", |k| names[k].as_str());
        let (t2, tau) = r.novelty.unwrap_or((f64::NAN, f64::NAN));
        text.push_str(&format!(
            "{},{},{},{},{},{},{}",
            io::csv_field(&p.display().to_string()),
            io::csv_field(class),
            r.new,
            r.status.as_str(),
            cell(r.distance),
            cell(t2),
            cell(tau)
        ));
        for k in 0..names.len() {
            text.push(',');
            text.push_str(&cell(r.distances.get(k).copied().unwrap_or(f64::INFINITY)));
        }
        text.push('\n');
    }
    model.save(model_path)?;
    let mut out = Output::new(output);
    out.push(&text)?;
    let written = out.finish()?;
    let new = rows.iter().flatten().filter(|r| r.new).count();
    if clusterer.capped > 0 {
        eprintln!(
            "vctx: warning: {} images would have founded a class but the model has max_classes = {}: assigned to their nearest class (status capped), not trained",
            clusterer.capped, model.config.classifier.max_classes
        );
    }
    eprintln!(
        "vctx: clustered {} images, {} new classes; {} has {} classes{}",
        rows.len(),
        new,
        model_path.display(),
        names.len(),
        written.map_or(String::new(), |p| format!("; wrote {}", p.display()))
    );
    Ok(())
}
