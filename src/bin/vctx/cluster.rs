//! `vctx cluster`: on-line unsupervised learning over images in the given order (SPEC §5).

use std::io::Write;
use std::path::{Path, PathBuf};
use vctx::app::dataset::extract_files;
use vctx::app::io;
use vctx::error::{Error, Result};
use vctx::service::logs::Logs;
use vctx::{Backend, Config, Extractor, Model};

/// One output row; `distances` covers the classes that existed when the image came.
struct Row {
    path: String,
    class: usize,
    new: bool,
    distance: f64,
    distances: Vec<f64>,
}

/// Clusters `images` into `model` under `cfg.cluster` (saved to `model_path` at the end), writing the CSV
/// `path,class,new,distance,d_<class>...` to `output` (stdout when None).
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
    let feats = extract_files(&mut ex, images, "cluster")?;
    let mut logs = Logs::open(&cfg.files)?;
    let mut rows = Vec::with_capacity(images.len());
    // (class, samples still to train into it) after a new-class event.
    let mut pending: Option<(usize, usize)> = None;
    for (p, x) in images.iter().zip(&feats) {
        let name = p.display().to_string();
        if let Some((k, left)) = pending.filter(|&(_, left)| left > 0) {
            let distances = model.cluster_distances(x, &name)?;
            model.train_index(k, x, &name)?;
            pending = Some((k, left - 1));
            logs.decision(
                "cluster_extra",
                &name,
                &model.class_names()[k],
                false,
                distances[k],
            )?;
            rows.push(Row {
                path: name,
                class: k,
                new: false,
                distance: distances[k],
                distances,
            });
            continue;
        }
        let c = model.cluster(x, &cfg.cluster, &name)?;
        if c.new {
            pending = Some((c.class, extra));
        }
        let names = model.class_names();
        logs.features(&name, x)?;
        logs.distances(&name, &names, &c.distances)?;
        logs.decision("cluster", &name, &names[c.class], c.new, c.distance)?;
        rows.push(Row {
            path: name,
            class: c.class,
            new: c.new,
            distance: c.distance,
            distances: c.distances,
        });
    }
    let names = model.class_names();
    let mut text = String::from("path,class,new,distance");
    for n in &names {
        text.push_str(&format!(",d_{}", io::csv_field(n)));
    }
    text.push('\n');
    let cell = |v: f64| {
        if v.is_finite() {
            io::fmt_f64(v)
        } else {
            String::new()
        }
    };
    for r in &rows {
        text.push_str(&format!(
            "{},{},{},{}",
            io::csv_field(&r.path),
            io::csv_field(&names[r.class]),
            r.new,
            cell(r.distance)
        ));
        for k in 0..names.len() {
            text.push(',');
            text.push_str(&cell(r.distances.get(k).copied().unwrap_or(f64::INFINITY)));
        }
        text.push('\n');
    }
    model.save(model_path)?;
    let out_name = output.map_or_else(|| PathBuf::from("<stdout>"), Path::to_path_buf);
    let wio = |e: std::io::Error| Error::io(&out_name, e);
    let mut out = io::open_output(output)?;
    out.write_all(text.as_bytes()).map_err(wio)?;
    out.flush().map_err(wio)?;
    let new = rows.iter().filter(|r| r.new).count();
    eprintln!(
        "vctx: clustered {} images, {} new classes; {} has {} classes",
        rows.len(),
        new,
        model_path.display(),
        names.len()
    );
    Ok(())
}
